"""Run the benchmarks and write docs/benchmarks.md.

Every module ``benchmarks/bench_*.py`` exposes ``run() -> str`` returning one Markdown
section (a ``## Title`` line, what was measured, a table). ``--only NAME`` runs the modules
whose name contains NAME and replaces just their sections in an existing file.

    python benchmarks/run.py --out docs/benchmarks.md [--only gcom]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib.util
import os
import platform
import re
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        ncpu = len(os.sched_getaffinity(0))
    except AttributeError:
        ncpu = os.cpu_count() or 1
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    import numpy
    import scipy

    return (
        f"{cpu}, {ncpu} cores{mem}; Python {platform.python_version()}, numpy {numpy.__version__}, "
        f"scipy {scipy.__version__}; {platform.system()} {platform.release()}"
    )


def modules(only: str | None) -> list[Path]:
    mods = sorted(HERE.glob("bench_*.py"))
    return [m for m in mods if only is None or only in m.stem]


def load(path: Path):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


HEADER = """# Benchmarks

Measured by `make bench` (`python benchmarks/run.py --out docs/benchmarks.md`); each section
says what it times and what it compares against. Timings are wall-clock medians unless a
section says otherwise.

"""


def section_key(text: str) -> str:
    m = re.match(r"## (.+)", text.strip())
    return m.group(1).strip() if m else text[:40]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=HERE.parent / "docs" / "benchmarks.md")
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    sections: dict[str, str] = {}
    old = args.out.read_text() if (args.only and args.out.exists()) else ""
    for chunk in re.split(r"(?m)^(?=## )", old)[1:]:
        sections[section_key(chunk)] = chunk.strip() + "\n"
    for mod_path in modules(args.only):
        print(f"[bench] {mod_path.stem} ...", flush=True)
        t0 = time.perf_counter()
        text = load(mod_path).run().strip() + "\n"
        text += f"\n_Measured {stamp} on: {machine()}; section took {time.perf_counter() - t0:.0f} s._\n"
        sections[section_key(text)] = text
        print(text, flush=True)
    body = HEADER + "\n".join(sections.values())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".md.tmp")
    tmp.write_text(body)
    os.replace(tmp, args.out)
    print(f"[bench] wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
