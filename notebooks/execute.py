"""Execute notebooks and store their outputs: `python notebooks/execute.py [NAME.ipynb ...]`
(default: every notebook here). With `--check` the executed copy is not written back (CI:
tests/test_notebooks.py). Sources are the jupytext files in `src/`; after editing one,
`jupytext --to notebook --output NAME.ipynb src/NAME.py` regenerates the notebook."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def execute(path: Path, write: bool = True, timeout: int = 900) -> float:
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
    if write:
        nbformat.write(nb, path)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("notebooks", nargs="*")
    ap.add_argument("--check", action="store_true", help="execute without writing the outputs back")
    a = ap.parse_args(argv)
    paths = [HERE / n for n in a.notebooks] or sorted(HERE.glob("[0-9][0-9]_*.ipynb"))
    for p in paths:
        print(f"{p.name}: {execute(p, write=not a.check):.1f} s", flush=True)


if __name__ == "__main__":
    sys.exit(main())
