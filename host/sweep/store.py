"""Results on disk as they complete: Parquet part files, one row per run, written atomically
(a temporary name, then a rename), so an interrupted sweep keeps every part it finished and a
resumed one skips the points already there.

    store = ResultStore(Path("out/sweep/results"))
    store.done()             # the point ids on disk
    store.add(rows); store.flush()
    store.rows()             # every row, as dicts
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from host.errors import ConfigError


class ResultStore:
    def __init__(self, folder: Path, key: str = "point_id") -> None:
        self.folder, self.key = Path(folder), key
        self._pending: list[dict] = []

    def _parts(self) -> list[Path]:
        return sorted(self.folder.glob("part-*.parquet")) if self.folder.is_dir() else []

    def claim(self, fingerprint: str, fresh: bool = False) -> None:
        """Bind the folder to one spec: a resumed sweep must be the same spec (else ConfigError),
        `fresh` deletes what is there."""
        self.folder.mkdir(parents=True, exist_ok=True)
        manifest = self.folder / "manifest.json"
        if fresh:
            for p in self._parts():
                p.unlink()
        elif manifest.exists() and self._parts():
            had = json.loads(manifest.read_text()).get("fingerprint")
            if had != fingerprint:
                raise ConfigError(f"{self.folder}: holds results of another spec (fingerprint {had}, this one "
                                  f"{fingerprint}); use --fresh to start over or another --out")
        manifest.write_text(json.dumps({"fingerprint": fingerprint}))

    def done(self) -> set[str]:
        out: set[str] = set()
        for p in self._parts():
            out.update(pq.read_table(p, columns=[self.key]).column(self.key).to_pylist())
        return out

    def add(self, rows: list[dict]) -> None:
        self._pending += rows

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self) -> None:
        if not self._pending:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        parts = self._parts()
        n = int(parts[-1].stem.split("-")[1]) + 1 if parts else 0
        path = self.folder / f"part-{n:05d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(pa.Table.from_pylist(self._pending), tmp)
        os.replace(tmp, path)
        self._pending = []

    def rows(self) -> list[dict]:
        parts = self._parts()
        if not parts:
            return []
        table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options="default")
        return table.to_pylist()
