#!/usr/bin/env python3
"""Writes a Rerun blueprint (viewer layout) for a matfusion live-view recording.

usage: blueprint.py RECORDING.rrd OUT.rbl

Then `rerun RECORDING.rrd OUT.rbl` opens the recording in that layout: the mesh coloured by
the current albedo and by coverage (red unobserved, amber uncertain, green confident),
both seen from inside the room near a top corner, with the camera and its path; the frame;
roughness and specular with their one-sigma band; albedo confidence; coverage fractions;
per-frame latency. The eye is placed from the mesh's bounding box (read from the
recording), up being the box's shortest axis (a room is lower than it is wide).
"""
import sys

import numpy as np
import rerun as rr  # noqa: F401
import rerun.blueprint as rrb
from rerun.experimental import RrdReader


def main():
    rrd, out = sys.argv[1], sys.argv[2]
    positions = None
    entities = set()
    for chunk in RrdReader(rrd).stream():
        entities.add(chunk.entity_path)
        if chunk.entity_path == "/world/albedo" and chunk.is_static:
            b = chunk.to_record_batch()
            if "Mesh3D:vertex_positions" in b.schema.names:
                positions = np.array(b.column("Mesh3D:vertex_positions").to_pylist()[-1], dtype=float)
    if positions is None:
        raise SystemExit(f"{rrd}: no /world/albedo mesh")
    lo, hi = positions.min(0), positions.max(0)
    centre, ext = (lo + hi) / 2, hi - lo
    up = int(np.argmin(ext))
    eye_up = np.zeros(3)
    eye_up[up] = 1.0
    eye = centre + 0.42 * ext * np.array([1.0 if k != up else 0.0 for k in range(3)]) + 0.4 * ext * eye_up
    target = centre - 0.15 * ext * np.array([1.0 if k != up else 0.0 for k in range(3)]) - 0.3 * ext * eye_up

    # (Mid-path wildcards are not part of Rerun's content expressions: list the series.)
    lobes = sorted(e for e in entities if e.startswith("/objects/") and "/albedo_confidence" not in e)
    confidences = sorted(e for e in entities if e.startswith("/objects/") and e.endswith("/albedo_confidence"))

    def view3d(name, mesh):
        return rrb.Spatial3DView(
            name=name, origin="/world", contents=[mesh, "/world/camera/**", "/world/camera_path"],
            eye_controls=rrb.EyeControls3D(position=eye.tolist(), look_target=target.tolist(), eye_up=eye_up.tolist()))

    bp = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                view3d("albedo (current estimate)", "/world/albedo"),
                view3d("coverage: red unobserved, amber uncertain, green confident", "/world/coverage"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="frame", origin="/world/camera/image"),
                rrb.TimeSeriesView(name="roughness, specular (one sigma band)", origin="/objects",
                                   contents=lobes),
                rrb.TimeSeriesView(name="albedo confidence", origin="/objects",
                                   contents=confidences),
                rrb.TimeSeriesView(name="coverage (area fractions)", origin="/coverage"),
                rrb.TimeSeriesView(name="per-frame latency, ms", origin="/latency"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
    bp.save("matfusion", out)
    print(f"wrote {out} (eye {np.round(eye, 2)}, looking at {np.round(target, 2)}, up axis {'xyz'[up]})")


if __name__ == "__main__":
    main()
