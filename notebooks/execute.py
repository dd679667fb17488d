"""Execute the notebooks in place with their full settings and store their outputs.

    python notebooks/execute.py                      # every notebook under notebooks/
    python notebooks/execute.py dynamics_paper.ipynb # some of them (names or paths)

Each notebook runs top to bottom through nbclient on the kernel named `python3` (`--kernel` for another),
from a temporary working directory, with `CDPR_NOTEBOOK_QUICK` removed from the environment (the full
run: every notebook's `parameters` cell then sets `QUICK = False`), and is written back with its outputs.
Figures are stored as PNG at `FIGURE_DPI` (inline figures; the figure files a notebook displays keep
their own resolution). What changes from one run to the next without the results changing is stripped:
the cells' execution timestamps, the kernel's language_info version, widget state, the random part of
the temporary directories a notebook prints. A cell that fails
stops the run and leaves the notebook file as it was.

`tests/test_notebooks.py` runs the notebooks again with `CDPR_NOTEBOOK_QUICK=1` and checks what their
last cell prints (one `RESULTS {...}` JSON line); it also checks that the stored outputs are complete,
error-free and come from a full run. Rerun this script after a change to the code or to a notebook.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import nbclient
import nbformat

NOTEBOOK_DIR = Path(__file__).resolve().parent
FIGURE_DPI = 72  # inline figures: keeps each stored notebook around 1 MB
CELL_TIMEOUT_S = 3600
RESULTS_PREFIX = "RESULTS "

_SETUP = f"import matplotlib as _mpl\n_mpl.rcParams['figure.dpi'] = {FIGURE_DPI}\ndel _mpl\n"


def run(
    nb,
    *,
    quick: bool,
    kernel_name: str = "python3",
    cwd: str | Path | None = None,
    timeout: int = CELL_TIMEOUT_S,
):
    """Execute `nb` (an nbformat notebook, modified in place) with `CDPR_NOTEBOOK_QUICK=1` when `quick`,
    without it otherwise; returns the notebook. Raises nbclient's `CellExecutionError` on a failing cell."""
    saved = os.environ.get("CDPR_NOTEBOOK_QUICK")
    saved_backend = os.environ.get("MPLBACKEND")
    try:
        if quick:
            os.environ["CDPR_NOTEBOOK_QUICK"] = "1"
        else:
            os.environ.pop("CDPR_NOTEBOOK_QUICK", None)
        os.environ.pop("MPLBACKEND", None)  # the kernel then uses its inline backend
        with tempfile.TemporaryDirectory(prefix="cdpr_nb_") as tmp:
            where = str(cwd or tmp)
            client = nbclient.NotebookClient(
                nb,
                kernel_name=kernel_name,
                timeout=timeout,
                allow_errors=False,
                record_timing=True,
                resources={"metadata": {"path": where}},
            )
            with client.setup_kernel(cwd=where):
                # the figure resolution, set in the kernel before the first cell (not stored in the notebook)
                client.kc.execute(_SETUP, silent=True)
                for index, cell in enumerate(nb.cells):
                    client.execute_cell(cell, index)
    finally:
        for key, value in (("CDPR_NOTEBOOK_QUICK", saved), ("MPLBACKEND", saved_backend)):
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return nb


def cell_seconds(cell) -> float | None:
    """Seconds a code cell took, from the timing nbclient records (`run(..., record_timing)`)."""
    from datetime import datetime

    ex = cell.get("metadata", {}).get("execution", {})
    start, end = ex.get("iopub.execute_input"), ex.get("shell.execute_reply")
    if not (start and end):
        return None
    parse = lambda s: datetime.fromisoformat(s.replace("Z", "+00:00"))  # noqa: E731
    return (parse(end) - parse(start)).total_seconds()


def clean(nb):
    """Strip what changes between runs of the same code: cell timings, language_info, widget state, and
    the random part of the temporary directories a notebook prints (`/tmp/my_robot_XXXXXXXX/...`)."""
    temp = re.compile(
        re.escape(tempfile.gettempdir()) + r"/([A-Za-z0-9]+(?:_[A-Za-z0-9]+)*_)[A-Za-z0-9_]{8}\b"
    )
    for cell in nb.cells:
        cell.get("metadata", {}).pop("execution", None)
        if cell.cell_type == "code":
            for out in cell.get("outputs", []):
                out.get("metadata", {}).pop("execution", None)
                if out.get("output_type") == "stream":
                    out["text"] = temp.sub(r"/tmp/\1XXXXXXXX", out["text"])
    meta = nb.metadata
    meta.pop("widgets", None)
    meta.pop("papermill", None)
    meta["language_info"] = {"name": "python"}
    return nb


def results(nb) -> dict | None:
    """The `RESULTS {...}` JSON line the notebook's last code cell printed (None if there is none)."""
    import json

    code = [c for c in nb.cells if c.cell_type == "code"]
    if not code:
        return None
    for out in code[-1].get("outputs", []):
        if out.get("output_type") == "stream" and out.get("name") == "stdout":
            for line in out.get("text", "").splitlines():
                if line.startswith(RESULTS_PREFIX):
                    return json.loads(line[len(RESULTS_PREFIX) :])
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("notebooks", nargs="*", help="names or paths (default: every notebook under notebooks/)")
    ap.add_argument("--kernel", default="python3", help="kernel name (default python3)")
    args = ap.parse_args(argv)
    paths = [Path(p) if Path(p).exists() else NOTEBOOK_DIR / p for p in args.notebooks]
    paths = paths or sorted(NOTEBOOK_DIR.glob("*.ipynb"))
    for path in paths:
        t0 = time.perf_counter()
        nb = nbformat.read(path, as_version=4)
        try:
            run(nb, quick=False, kernel_name=args.kernel)
        except nbclient.exceptions.CellExecutionError as exc:
            print(f"{path.name}: a cell failed, file left as it was\n{exc}", file=sys.stderr)
            return 1
        slow = sorted(((cell_seconds(c) or 0.0, i) for i, c in enumerate(nb.cells)), reverse=True)[:3]
        nbformat.write(clean(nb), path)
        print(
            f"{path.name}: {time.perf_counter() - t0:.0f} s, {path.stat().st_size / 1e6:.2f} MB; slowest "
            f"cells " + ", ".join(f"[{i}] {s:.0f} s" for s, i in slow),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
