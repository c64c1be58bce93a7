"""A spec's blocks as a list of design points, made in one process from the seed alone (so the
points, and with them the results, are the same whatever runs them).

A point is one plant and one controller model: every configuration of the study runs on it (the
feed-forward is computed once per point). `errors` holds the relative model error of each
parameter (spec.GROUPS), `values` the other factors; both complete, with the nominal values where
a block does not set a factor.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from host.errors import ConfigError
from host.sweep.spec import ERROR_FACTORS, GROUPS, Block, Distribution, SweepSpec
from host.loop.runs import StudySetup
from sim_plant.plant import DEFAULT_DT_S

PARAMETERS = tuple(p for g in GROUPS.values() for p in g)


@dataclass(frozen=True)
class Point:
    block: str
    index: int
    level: float                  # the block's largest |model error| (grid: this point's), for the report
    errors: dict[str, float]      # parameter -> relative model error
    values: dict[str, float]      # payload_kg, encoder_bits, sample_period_s, actuation_delay_periods, observer_l_per_s

    @property
    def point_id(self) -> str:
        return f"{self.block}/{self.index:05d}"


def nominal_values(setup: StudySetup) -> dict[str, float]:
    j = setup.joints[0]
    return {"payload_kg": 0.0, "encoder_bits": int(round(math.log2(setup.robot.encoder.counts_per_rev))),
            "sample_period_s": j.ts_s, "actuation_delay_periods": j.actuation_delay_periods,
            "observer_l_per_s": j.l_per_s}


def _check_period(ts: float, where: str) -> None:
    n = round(ts / DEFAULT_DT_S)
    if n < 1 or abs(n * DEFAULT_DT_S - ts) > 1e-12:
        raise ConfigError(f"{where}: sample_period_s = {ts!r} must be a multiple of the plant's step {DEFAULT_DT_S} s")


def _draw(rng: np.random.Generator, d: Distribution) -> float:
    return float(rng.uniform(d.a, d.b)) if d.kind == "uniform" else float(rng.normal(d.a, d.b))


def _point(block: Block, index: int, chosen: dict[str, float], per_param: dict[str, float],
           nominal: dict[str, float], level: float) -> Point:
    errors = {p: 0.0 for p in PARAMETERS}
    for f in ERROR_FACTORS:
        if f in chosen:
            for p in GROUPS[f.removesuffix("_error_rel")]:
                errors[p] = chosen[f]
    errors.update(per_param)
    values = {k: chosen.get(k, v) for k, v in nominal.items()}
    return Point(block=block.name, index=index, level=level, errors=errors, values=values)


def _grid(block: Block, nominal: dict[str, float]) -> list[Point]:
    names = list(block.factors)
    out = []
    for i, combo in enumerate(itertools.product(*(block.factors[n] for n in names))):
        chosen = dict(zip(names, combo))
        level = max((abs(chosen[f]) for f in ERROR_FACTORS if f in chosen), default=0.0)
        out.append(_point(block, i, chosen, {}, nominal, level))
    return out


def _monte_carlo(block: Block, nominal: dict[str, float], seed: int, block_index: int) -> list[Point]:
    rng = np.random.default_rng([seed, block_index])
    level = max((max(abs(d.a), abs(d.b)) if d.kind == "uniform" else abs(d.a) + 2 * d.b
                 for f, d in block.factors.items() if f in ERROR_FACTORS and isinstance(d, Distribution)),
                default=0.0)
    out = []
    for i in range(block.draws):
        chosen: dict[str, float] = {}
        per_param: dict[str, float] = {}
        for f, d in block.factors.items():          # in the spec's order: part of the seed's meaning
            if not isinstance(d, Distribution):
                chosen[f] = d[0]
            elif f in ERROR_FACTORS:
                for p in GROUPS[f.removesuffix("_error_rel")]:
                    per_param[p] = _draw(rng, d)
            else:
                chosen[f] = _draw(rng, d)
        out.append(_point(block, i, chosen, per_param, nominal, level))
    return out


def expand(spec: SweepSpec, setup: StudySetup) -> list[Point]:
    """Every point of every block, in a fixed order."""
    nominal = nominal_values(setup)
    points: list[Point] = []
    for b, block in enumerate(spec.blocks):
        pts = _grid(block, nominal) if block.kind == "grid" else _monte_carlo(block, nominal, spec.seed, b)
        for p in pts:
            _check_period(p.values["sample_period_s"], f"block[{b}] ({block.name}).factors.sample_period_s")
        points += pts
    return points
