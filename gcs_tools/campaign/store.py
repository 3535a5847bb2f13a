"""A campaign's results folder: rows kept as they arrive, one Parquet file at the end.

``DIR/campaign.toml`` is the spec as given and ``DIR/campaign.json`` its digest: a folder holds
one campaign, and a different spec is refused rather than mixed in. While flying, rows are
written every ``FLUSH_S`` seconds as ``DIR/parts/part-*.parquet`` (each written to a temporary
name and renamed, so a part is whole or absent). So an interrupted or killed campaign keeps
what it flew, and the next run of the same spec into the same folder flies only what is
missing. At the end the parts are merged into ``DIR/runs.parquet``, one row per run in the
spec's order, with the spec, its digest, the project version and the machine in the file's
metadata; the parts are then removed. A run id seen twice (a part that outlived the merge) is
kept once.
"""

from __future__ import annotations

import json
import os
import time

import pyarrow as pa
import pyarrow.parquet as pq

from gcs_tools import version
from gcs_tools.campaign import runs as R
from gcs_tools.campaign.spec import CampaignSpec

FLUSH_S = 1.0
RESULTS = "runs.parquet"


class SpecMismatch(ValueError):
    """The folder holds the results of another spec."""


def schema(spec: CampaignSpec) -> pa.Schema:
    fields = []
    for c in R.columns(spec):
        if c in R.STRING_COLUMNS:
            fields.append(pa.field(c, pa.string()))
        elif c in R.INT_COLUMNS:
            fields.append(pa.field(c, pa.int64()))
        else:
            fields.append(pa.field(c, pa.float64()))
    return pa.schema(fields)


def _atomic_write(table: pa.Table, path: str) -> None:
    tmp = path + ".tmp"
    pq.write_table(table, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class Store:
    """The results folder of one campaign (see the module's doc)."""

    def __init__(self, out_dir: str, spec: CampaignSpec, spec_text: str, machine: dict):
        self.dir, self.spec, self.machine = out_dir, spec, machine
        self.schema = schema(spec)
        self.parts = os.path.join(out_dir, "parts")
        meta = os.path.join(out_dir, "campaign.json")
        if os.path.exists(meta):
            with open(meta) as fh:
                held = json.load(fh).get("digest")
            if held != spec.digest:
                raise SpecMismatch(f"{out_dir} holds the campaign of another spec (digest "
                                   f"{held}, this one {spec.digest}): give another --out")
        os.makedirs(self.parts, exist_ok=True)
        if not os.path.exists(meta):
            with open(os.path.join(out_dir, "campaign.toml"), "w") as fh:
                fh.write(spec_text)
            with open(meta + ".tmp", "w") as fh:
                json.dump({"digest": spec.digest, "spec": spec.as_dict()}, fh, indent=2)
            os.replace(meta + ".tmp", meta)
        self.rows = held_rows(out_dir, set_aside_damaged=True)
        self._pending: list[dict] = []
        self._last = time.monotonic()
        self._n = 0

    @property
    def done(self) -> set[str]:
        return set(self.rows)

    def add(self, row: dict) -> None:
        """Keep ``row``; written to a part within ``FLUSH_S`` (or at :meth:`flush`)."""
        if row["run_id"] in self.rows:
            return
        self.rows[row["run_id"]] = row
        self._pending.append(row)
        if time.monotonic() - self._last >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        if self._pending:
            table = pa.Table.from_pylist(self._pending, schema=self.schema)
            self._n += 1
            name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._n:06d}.parquet"
            _atomic_write(table, os.path.join(self.parts, name))
            self._pending = []
        self._last = time.monotonic()

    def finish(self) -> str:
        """Merge every row into ``runs.parquet`` (the spec's order); returns its path."""
        self.flush()
        order = {r.run_id: k for k, r in enumerate(self.spec.all_runs())}
        rows = sorted((r for r in self.rows.values() if r["run_id"] in order),
                      key=lambda r: order[r["run_id"]])
        table = pa.Table.from_pylist(rows, schema=self.schema)
        table = table.replace_schema_metadata({
            "airship.spec": json.dumps(self.spec.as_dict(), sort_keys=True),
            "airship.digest": self.spec.digest,
            "airship.version": version(),
            "airship.machine": json.dumps(self.machine, sort_keys=True),
        })
        path = os.path.join(self.dir, RESULTS)
        _atomic_write(table, path)
        for f in os.listdir(self.parts):
            os.remove(os.path.join(self.parts, f))
        return path


def _files(out_dir: str) -> list[str]:
    """The Parquet files of ``out_dir``: ``runs.parquet`` first, then the parts in order."""
    out = [os.path.join(out_dir, RESULTS)] if os.path.exists(
        os.path.join(out_dir, RESULTS)) else []
    parts = os.path.join(out_dir, "parts")
    if os.path.isdir(parts):
        out += sorted(os.path.join(parts, f) for f in os.listdir(parts)
                      if f.endswith(".parquet"))
    return out


def held_rows(out_dir: str, set_aside_damaged: bool = False) -> dict[str, dict]:
    """The rows ``out_dir`` holds, by run id (the first of a run seen twice), finished or not.
    A file that cannot be read is skipped, or with ``set_aside_damaged`` renamed
    ``*.damaged`` so that its runs are flown again; nothing else is written."""
    rows = {}
    for path in _files(out_dir):
        try:
            for r in pq.read_table(path).to_pylist():
                rows.setdefault(r["run_id"], r)
        except (OSError, pa.ArrowInvalid):
            if set_aside_damaged:
                os.replace(path, path + ".damaged")
    return rows
