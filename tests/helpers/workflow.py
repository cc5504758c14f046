"""Python step functions and small helpers for the workflow and batch tests.

The step functions are cheap and deterministic. Each appends its step id to the file named
by ``params["log"]`` when given, so tests can count what really ran.
"""

from __future__ import annotations

import json
import os
import textwrap
import time
from pathlib import Path

import numpy as np

from gcomreg.cli.main import main
from gcomreg.errors import InputError
from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.nifti import write_nifti
from gcomreg.motion import RigidMotion
from tests.helpers.phantoms import blob_phantom

HERE = Path(__file__).resolve().parents[2]  # the repository: tests.helpers is importable from it

#: ``(mu, method)`` of a study's ``mu_estimates`` (issue 13): every method with its own and with the
#: reference μ-map, realigned only for PA and GCOM + refine.
MU_ESTIMATE_KINDS = {
    *((mu, m) for mu in ("own", "reference") for m in ("gcom", "pa", "gcom+refine")),
    ("realigned", "pa"),
    ("realigned", "gcom+refine"),
}


def _note(ctx) -> None:
    log = ctx.params.get("log")
    if log:
        with open(log, "a", encoding="utf-8") as f:
            f.write(ctx.step_id + "\n")


def write_text(ctx) -> None:
    """Write ``params["text"]`` to every output, after sleeping ``params["sleep"]`` seconds."""
    _note(ctx)
    time.sleep(float(ctx.params.get("sleep", 0.0)))
    for out in ctx.outputs.values():
        for p in out if isinstance(out, list) else [out]:
            atomic_write_text(p, f"{ctx.params['text']}\n")


def concat(ctx) -> None:
    """Output ``out``: the texts of input ``parts`` in order, then ``params["suffix"]``."""
    _note(ctx)
    parts = ctx.inputs["parts"]
    parts = parts if isinstance(parts, list) else [parts]
    text = "".join(p.read_text(encoding="utf-8") for p in parts) + str(ctx.params.get("suffix", ""))
    atomic_write_text(ctx.outputs["out"], text)


def describe_context(ctx) -> None:
    """Write what the step received (paths as text) as JSON to output ``out``."""

    def text(v):
        return [str(x) for x in v] if isinstance(v, list) else str(v)

    atomic_write_text(
        ctx.outputs["out"],
        json.dumps(
            {
                "step_id": ctx.step_id,
                "params": ctx.params,
                "matrix": ctx.matrix,
                "inputs": {k: text(v) for k, v in ctx.inputs.items()},
                "outputs": {k: text(v) for k, v in ctx.outputs.items()},
                "input_matrix": ctx.input_matrix,
                "out_dir": str(ctx.out_dir),
            },
            indent=1,
        ),
    )


def fail(ctx) -> None:
    """Write the output, then fail (the runner must remove what was written)."""
    _note(ctx)
    atomic_write_text(ctx.outputs["out"], "partial\n")
    raise InputError("deliberate failure")


def fail_once(ctx) -> None:
    """Fail the first time (creating ``params["marker"]``), succeed afterwards."""
    _note(ctx)
    marker = Path(ctx.params["marker"])
    if not marker.exists():
        marker.write_text("failed once\n")
        raise InputError("failing the first time")
    atomic_write_text(ctx.outputs["out"], "second time lucky\n")


def kill_once(ctx) -> None:
    """Kill this worker process the first time (creating ``params["marker"]``)."""
    _note(ctx)
    marker = Path(ctx.params["marker"])
    if not marker.exists():
        marker.write_text("killed once\n")
        os._exit(17)
    atomic_write_text(ctx.outputs["out"], "survived\n")


def kill_always(ctx) -> None:
    """Kill this worker process, every time."""
    _note(ctx)
    os._exit(17)


def make_pair(ctx) -> None:
    """Outputs ``reference``/``moving``: a 24³ blob phantom and its copy moved by the motion in
    ``params`` (``rotation_deg``, ``translation_mm`` about the world origin); ``truth``: its
    matrix."""
    _note(ctx)
    shape = (int(ctx.params.get("size", 24)),) * 3
    truth = RigidMotion.from_euler(
        tuple(ctx.params["rotation_deg"]),
        translation_mm=tuple(ctx.params["translation_mm"]),
        center_mm=(0.0, 0.0, 0.0),
    )
    write_nifti(ctx.outputs["reference"], blob_phantom(shape))
    write_nifti(ctx.outputs["moving"], blob_phantom(shape, motion=truth))
    if "truth" in ctx.outputs:
        atomic_write_text(ctx.outputs["truth"], json.dumps({"matrix": truth.matrix.tolist()}))


def write_pair(
    folder: Path, *, rotation_deg=(0.0, 8.0, 0.0), translation_mm=(3.0, -2.0, 1.0), size: int = 24
) -> tuple[Path, Path, np.ndarray]:
    """Write ``ref.nii.gz`` and ``mov.nii.gz`` into ``folder``; return them and the true matrix."""
    folder.mkdir(parents=True, exist_ok=True)
    truth = RigidMotion.from_euler(rotation_deg, translation_mm=translation_mm, center_mm=(0, 0, 0))
    write_nifti(folder / "ref.nii.gz", blob_phantom((size,) * 3))
    write_nifti(folder / "mov.nii.gz", blob_phantom((size,) * 3, motion=truth))
    return folder / "ref.nii.gz", folder / "mov.nii.gz", truth.matrix


def write_workflow(folder: Path, text: str, name: str = "wf.yaml") -> Path:
    """Write a workflow file (``text`` is dedented) and return its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return path


def write_steps(folder: Path, steps: str, *, variables: dict | None = None, name: str = "wf.yaml") -> Path:
    """Write a workflow of ``steps`` (the YAML list below ``steps:``; dedented) under the schema line
    and, when given, ``vars:`` (``variables`` as a flow mapping); return its path."""
    head = ["schema: gcomreg-workflow/1"]
    if variables is not None:
        head.append("vars: " + json.dumps(variables))
    body = textwrap.indent(textwrap.dedent(steps).strip("\n"), "  ")
    return write_workflow(folder, "\n".join([*head, "steps:", body]) + "\n", name)


def run(*args: object) -> int:
    """``gcomreg run ARGS...`` in-process, quiet unless ``--dry-run``; the exit status."""
    argv = ["run", *(str(a) for a in args)]
    if "--dry-run" not in argv and "-q" not in argv:
        argv.append("-q")
    return main(argv)


def provenance(out: Path) -> dict:
    return json.loads((out / "provenance.json").read_text(encoding="utf-8"))


def statuses(out: Path) -> dict[str, str]:
    """Step id → status of the last run in ``out``."""
    return {s["id"]: s["status"] for s in provenance(out)["steps"]}


def calls(log: Path) -> list[str]:
    return log.read_text(encoding="utf-8").split() if log.exists() else []


def json_result(ctx) -> None:
    """Output ``out``: JSON with the lines and length of the input texts; fails if asked to."""
    _note(ctx)
    if ctx.params.get("fail"):
        raise InputError(f"{ctx.step_id}: asked to fail")
    parts = ctx.inputs["parts"]
    text = "".join(p.read_text(encoding="utf-8") for p in (parts if isinstance(parts, list) else [parts]))
    atomic_write_text(ctx.outputs["out"], json.dumps({"length": len(text), "items": text.split()}))
