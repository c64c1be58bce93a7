"""The architecture as a specification: imports point one way, nothing hides from it, and every
table has one source (the others are derived from it, and checked here against it)."""
from __future__ import annotations

import ast
import dataclasses
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.exclusive import EXCLUSIVE_FILES, HEAVY_FILES_LONGEST_FIRST

from host.canbus import dbc, wire
from host.control import fw
from host.control.params import PARAM_TABLE, TOML_KEY_OF_FIELD, JointControlParams, load_joint_params, param_table
from host.paths import CONTROL_TOML, PLANT_TOML, REPO

PY_SOURCES = sorted(p for d in ("host", "sim_plant", "tests", "firmware/tools", "firmware/bench")
                    for p in (REPO / d).rglob("*.py"))
BIN = Path(sys.executable).parent


def test_the_layer_contract_holds():
    """tests -> host -> sim_plant, sim_plant free of CAN, C and host, and host's own layers
    (pyproject.toml [tool.importlinter]); lint-imports fails on any import against them."""
    r = subprocess.run([str(BIN / "lint-imports"), "--no-cache"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert re.search(r"Contracts: \d+ kept, 0 broken", r.stdout)


def _violations(check) -> list[str]:
    out = []
    for path in PY_SOURCES:
        src = path.read_text()
        tree = ast.parse(src, filename=str(path))
        out += [f"{path.relative_to(REPO)}:{n.lineno}: {what}" for n, what in check(tree, src.splitlines())]
    return out


def test_no_import_hides_inside_a_function():
    """A function-level import is how a cycle hides from the contract: there is none."""
    def check(tree, lines):
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for n in ast.walk(fn):
                    if isinstance(n, (ast.Import, ast.ImportFrom)):
                        yield n, f"import inside {fn.name}()"
    assert _violations(check) == []


def test_no_error_is_swallowed_with_pass():
    """`except: pass` never; a handler that only moves on (`continue`, `...`, `return None`) says
    why in a comment on its line."""
    def moves_on(s: ast.stmt) -> bool:
        return (isinstance(s, ast.Continue) or (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))
                or (isinstance(s, ast.Return) and (s.value is None or getattr(s.value, "value", 0) is None)))

    def check(tree, lines):
        for n in ast.walk(tree):
            if not isinstance(n, ast.ExceptHandler):
                continue
            if any(isinstance(s, ast.Pass) for s in n.body):
                yield n, "except ...: pass"
            elif (len(n.body) == 1 and moves_on(n.body[0])
                  and "#" not in lines[n.lineno - 1] + lines[n.body[0].lineno - 1]):
                yield n, "a handler that moves on without saying why"
    assert _violations(check) == []


@pytest.mark.skipif(shutil.which("ruff", path=str(BIN)) is None, reason="ruff not installed")
def test_no_undefined_name_or_unused_import():
    """pyflakes' rules (ruff F): a name that a move left undefined fails here, not in a HIL run."""
    r = subprocess.run([str(BIN / "ruff"), "check", "--no-cache", "--select", "F", "--output-format", "concise",
                        "host", "sim_plant", "tests", "firmware/tools"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:]


# --- one source per table ----------------------------------------------------------------------

def test_the_parameter_table_is_the_c_cores_field_for_field():
    """jfw_params.def, parsed by Python, against the C core built from the same file."""
    ffi, lib = fw.load_library()
    assert int(lib.JFW_N_PARAMS) == len(PARAM_TABLE)
    lo, hi, dflt = ffi.new("int64_t *"), ffi.new("int64_t *"), ffi.new("int64_t *")
    for p in PARAM_TABLE:
        assert ffi.string(lib.jfw_param_name(p.index)).decode() == p.name
        assert lib.jfw_param_range(p.index, lo, hi) == 0
        assert (lo[0], hi[0]) == (p.min_micro, p.max_micro), p.name
        has = bool(lib.jfw_param_default(p.index, dflt))
        assert has == (p.default_micro is not None), p.name
        if has:
            assert dflt[0] == p.default_micro, p.name
    assert [name for name, _ in ffi.typeof("jfw_params_t").fields] == [p.name for p in PARAM_TABLE]


def test_the_python_parameters_are_derived_from_the_table():
    fields = dataclasses.fields(JointControlParams)
    control = [p for p in PARAM_TABLE if p.default_micro is None]
    assert [f.name for f in fields] == [p.name for p in control]
    assert all((f.type is int) == p.integer for f, p in zip(fields, control))
    assert set(TOML_KEY_OF_FIELD) == {p.name for p in control} and all(TOML_KEY_OF_FIELD.values())
    assert fw.C_PARAM_FIELDS == [p.name for p in PARAM_TABLE]


def test_every_control_field_is_read_from_the_toml_key_the_table_names():
    """jfw_params.def's TOML key of a field is where load_joint_params takes its value: each key
    exists in the shipped files, and every joint's value is the file's (the gains per rad)."""
    files = {name: tomllib.loads(path.read_text()) for name, path in (("plant", PLANT_TOML), ("control", CONTROL_TOML))}
    joints = load_joint_params()
    for p in PARAM_TABLE:
        if p.default_micro is not None:
            continue
        section, key = p.toml_key.split(".", 1)
        where = [f for f in files.values() if key in f.get(section, {})]
        assert len(where) == 1, (p.name, p.toml_key)
        value = where[0][section][key]
        for i, jp in enumerate(joints):
            want = value[i] if isinstance(value, list) else value
            assert getattr(jp, p.name) == want, (p.name, p.toml_key, i)


def test_the_control_modes_of_the_dbc_are_the_cores():
    ffi, _ = fw.load_library()
    assert {v: k.removeprefix("JFW_MODE_") for v, k in ffi.typeof("jfw_mode_t").elements.items()} == \
        {m.value: m.name for m in dbc.Mode}


def test_error_names_come_from_jointfw_h():
    text = (REPO / "firmware" / "include" / "jointfw.h").read_text()
    in_header = {int(v): k for k, v in re.findall(r"^\s*(JFW_(?:OK|E_[A-Z0-9_]+))\s*=\s*(\d+)", text, re.M)}
    assert fw.error_names() == in_header
    assert fw.error_for(321).code == 321 and "JFW_E_E2E_CRC" in str(fw.error_for(321))


def test_the_wire_scales_are_the_cores_q_formats():
    """The SETPOINT and TORQUE signals carry the core's formats, named in jointfw.h's fields, but
    for vel_ref: Q18 on the wire, Q22 in the core (the node scales it by the difference, taken from
    the DBC's binary point in build/gen/fj_dbc.h and static-asserted there)."""
    ffi, _ = fw.load_library()
    q = {name: int(m.group(1)) for t in ("jfw_inputs_t", "jfw_outputs_t")
         for name, _ in ffi.typeof(t).fields if (m := re.search(r"_q(\d+)$", name))}
    assert dbc.frac_bits("SETPOINT", "pos_ref_rad") == q["pos_ref_q24"] == fw.Q_ANGLE
    assert dbc.frac_bits("SETPOINT", "tau_ff_nm") == q["tau_ff_q16"] == fw.Q_TORQUE
    assert dbc.frac_bits("TORQUE", "tau_cmd_nm") == q["tau_cmd_q16"]
    assert q["vel_ref_q22"] == fw.Q_VEL and q["torsion_q28"] == fw.Q_TORSION
    assert dbc.frac_bits("SETPOINT", "vel_ref_rad_s") == 18 == q["vel_ref_q22"] - 4


def test_the_python_enums_are_the_dbc_value_tables():
    for enum_t, (msg, sig) in ((wire.NmtCommand, ("NMT", "nmt_command")), (wire.DriverState, ("HEARTBEAT", "hb_state")),
                               (wire.Mode, ("SETPOINT", "mode")), (wire.ParamStatus, ("PARAM_RESPONSE", "param_status"))):
        assert {m.value: m.name for m in enum_t} == {int(k): str(v) for k, v in dbc.signal(msg, sig).choices.items()}


def test_a_table_row_that_is_not_a_constant_expression_is_refused(tmp_path):
    bad = tmp_path / "bad.def"
    bad.write_text('JFW_PARAM(x, "s", 1, __import__("os").getpid(), 0, JFW_NO_DEFAULT, "")\n')
    with pytest.raises(ValueError, match="not a constant expression"):
        param_table(bad)


def test_every_wire_message_class_carries_exactly_its_dbc_signals():
    """The typed messages of host/canbus/wire.py against the DBC: the same signals (the CRC is
    computed, not a field), enums where the DBC has a value table."""
    for t in wire.MESSAGE_TYPES:
        m = dbc.message(t.DBC_NAME)
        sigs = [s.name for s in m.signals if s.name != "e2e_crc8"]
        fields = {f.name: f.type for f in dataclasses.fields(t)}
        assert sorted(fields) == sorted(sigs), t.DBC_NAME
        for s in m.signals:
            if s.choices and s.name in fields:
                assert hasattr(dbc, str(fields[s.name])), (t.DBC_NAME, s.name, fields[s.name])


def test_the_node_layers_files_call_one_way():
    """firmware/node: node_rx.c dispatches to the services (NMT, parameters, cyclic streams) after
    node_auth.c's check, the services call node.c, node.c calls none of them, only node_keys.c (the
    keys and the MAC of a sent frame, a leaf on the authenticator, as cmac.c is one): no two files
    call each other, no cycle."""
    files = sorted((REPO / "firmware" / "node").glob("*.c"))
    texts = {f.name: re.sub(r"/\*.*?\*/|//[^\n]*", "", f.read_text(), flags=re.S) for f in files}
    defined = {name: set(re.findall(r"^[a-z][\w \*]*?\b(\w+)\(", t, re.M)) - {"if", "for", "while", "switch", "return"}
               for name, t in texts.items()}
    owner = {fn: name for name, fns in defined.items() for fn in fns if not re.search(rf"^static\b[^\n]*\b{fn}\(",
                                                                                      texts[name], re.M)}
    calls = {name: {owner[c] for c in re.findall(r"\b(\w+)\(", t) if owner.get(c, name) != name}
             for name, t in texts.items()}
    assert set(texts) == {"node.c", "node_nmt.c", "node_params.c", "node_cyclic.c", "node_rx.c", "cmac.c",
                          "secoc.c", "node_keys.c", "node_auth.c"}
    assert calls["node.c"] <= {"node_keys.c"}   # its frames sealed with the node's keys, a leaf
    assert calls["node_keys.c"] <= {"secoc.c", "cmac.c"}
    assert calls["node_rx.c"] >= {"node_auth.c"}   # every command frame checked before its service
    assert calls["cmac.c"] == set()          # AES and CMAC: a leaf the services may call
    assert calls["secoc.c"] == {"cmac.c"}    # the frame's authenticator, on CMAC only
    assert calls["node_rx.c"] >= {"node_nmt.c", "node_params.c", "node_cyclic.c"}

    def reaches(a: str, seen: set[str]) -> set[str]:
        for b in calls[a] - seen:
            seen |= {b} | reaches(b, seen | {b})
        return seen
    for name in texts:
        assert name not in reaches(name, set()), (name, calls)


def test_every_test_file_that_takes_a_lock_is_placed_in_the_suites_order():
    """A file that takes the wall-clock lock but is ranked as one that takes none would wait for
    the fault suite idle on its worker (tests/exclusive.py)."""
    tests = Path(__file__).resolve().parent
    locking = {p.name for p in tests.rglob("test_*.py") if p.name != Path(__file__).name
               and re.search(r"\b(cpu_heavy|wallclock_exclusive)\(\)", p.read_text())}
    assert locking == set(EXCLUSIVE_FILES) | set(HEAVY_FILES_LONGEST_FIRST)
