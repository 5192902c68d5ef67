"""A run's episodes as one table (Parquet or CSV) for pandas/polars users: `flaplab export RUN`.

One row per recorded episode. Columns:
  episode, reward, out_of_bounds, oob_reason, degrees_out, punishment, fault (kinds joined by
  "+", "" if none), frequency_hz, mean_amplitude_deg
  action_0 ... action_{d-1}           the action z the optimiser asked (in [-1, 1])
  q1_coeff_0 ..., q2_coeff_0 ...      the trajectory's Fourier coefficients [rad]
  integral_<name>                     the episode's integrals of u (null when it did not run)
  result_<name>                       EPISODE_RESULT fields (null when it did not run)
  timing_<name>                       wall and device timing [s]
  telemetry                           the episode's telemetry file (relative to the run)
plus run-wide columns experiment, optimiser and seed, so tables of several runs concatenate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from .errors import FlaplabError
from .runs import RunDir

FORMATS = ("parquet", "csv")


def _flat(prefix: str, d: Any) -> dict[str, Any]:
    if not isinstance(d, dict):
        return {}
    return {f"{prefix}_{k}": v for k, v in d.items() if not isinstance(v, (dict, list))}


def _list(prefix: str, values: Any) -> dict[str, Any]:
    return {f"{prefix}_{i}": float(v) for i, v in enumerate(values or ())}


def episode_rows(run: RunDir) -> list[dict[str, Any]]:
    exp = run.config.get("experiment", {})
    rows = []
    for e in run.episodes:
        fault = e.get("fault")
        row = {
            "experiment": exp.get("name"),
            "optimiser": exp.get("optimiser"),
            "seed": run.config.get("seed"),
            "episode": e["episode"],
            "reward": float(e["reward"]),
            "out_of_bounds": bool(e.get("out_of_bounds")),
            "oob_reason": e.get("oob_reason"),
            "degrees_out": e.get("degrees_out"),
            "punishment": e.get("punishment"),
            "fault": "+".join(fault) if isinstance(fault, list) else (fault or ""),
            "frequency_hz": e.get("frequency_hz"),
            "mean_amplitude_deg": e.get("mean_amplitude_deg"),
            **_list("action", e.get("action")),
            **_list("q1_coeff", e.get("q1_coeffs_rad")),
            **_list("q2_coeff", e.get("q2_coeffs_rad")),
            **_flat("integral", e.get("integrals")),
            **_flat("result", e.get("result")),
            **_flat("timing", e.get("timing")),
            "telemetry": e.get("telemetry"),
        }
        rows.append(row)
    return rows


def episodes_table(run: RunDir) -> pa.Table:
    """The run's episodes as an Arrow table (columns in the module docstring)."""
    rows = episode_rows(run)
    if not rows:
        raise FlaplabError(f"{run.path} has no recorded episode to export yet")
    names: list[str] = []
    for r in rows:  # the union of the keys, in first-seen order (a run's early episodes may all
        for k in r:  # be out of bounds, with no result columns yet)
            if k not in names:
                names.append(k)
    columns = {k: [r.get(k) for r in rows] for k in names}
    return pa.table(columns)


def export_run(run_dir: Path | str, out: Path | str | None = None, fmt: str | None = None) -> Path:
    """Write the run's episodes table; `out` default <run>/episodes.parquet (or .csv); the
    format from `fmt` or the file's suffix."""
    run, _ = RunDir.open(Path(run_dir))
    if fmt is None:
        fmt = Path(out).suffix.lstrip(".") if out is not None else "parquet"
    if fmt not in FORMATS:
        raise FlaplabError(f"export: unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    path = Path(out) if out is not None else run.path / f"episodes.{fmt}"
    table = episodes_table(run)
    tmp = path.with_name(f".{path.name}.tmp")
    if fmt == "parquet":
        pq.write_table(table, tmp)
    else:
        pa_csv.write_csv(table, tmp)
    tmp.replace(path)
    return path
