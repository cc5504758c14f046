"""The example's python step: score each estimated motion against the subject's truth.

A python step receives one :class:`gcomreg.workflow.StepContext`: absolute paths of its
declared inputs and outputs, its parameters, and, for an input written as one reference
to a matrix step (``${estimate.output}``), the matrix combination behind each path.
"""

from __future__ import annotations

import json

import numpy as np

from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.volume import grid_points_mm


def score(ctx) -> None:  # type: ignore[no-untyped-def]
    """Output ``scores``: per method, the rotation error (deg) and the mean displacement
    error (mm) over the reference object's voxels (counts above 10 % of the maximum)."""
    ref = read_volume(ctx.inputs["reference"])
    points = grid_points_mm(ref, ref.data > 0.1 * ref.data.max())
    truth = RigidMotion.from_matrix(np.asarray(json.loads(ctx.inputs["truth"].read_text())["matrix"]))
    scores = {}
    for path, case in zip(ctx.inputs["motions"], ctx.input_matrix["motions"], strict=True):
        est = read_motion_file(path).frames[0].motion
        err = motion_error(est, truth, points_mm=points, center_mm=points.mean(axis=0))
        scores[case["method"]] = {
            "rotation_error_deg": round(err.rotation_error_deg, 4),
            "mean_displacement_error_mm": round(err.mean_displacement_error_mm, 4),
        }
    atomic_write_text(ctx.outputs["scores"], json.dumps(scores, indent=1) + "\n")
