"""Write a recorded episode as a rerun `.rrd` recording (rerun-sdk: the optional `viz` extra)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from artifacts.episodes import Episode
from dashboard.replay_tab import CLOUD_COLOURS, HAND_COLOUR, OBJECT_COLOUR, shape_mesh
from sim.constants import TABLE_CENTRE

TIMELINE = "step"


def _rerun():
    try:
        import rerun
    except ImportError as exc:
        raise RuntimeError(
            "export-rrd needs rerun-sdk: install the viz extra (`pip install -e '.[viz]'`)."
        ) from exc
    return rerun


def _entity(i: int, name: str) -> str:
    return f"world/bodies/{i:02d}_{re.sub(r'[^A-Za-z0-9_]', '_', name)}"


def export_episode(episode: Episode, path: Path, recording: str = "dexforge-episode") -> Path:
    """Log the episode's bodies (static shapes, per-step poses), object, goal, cloud and success."""
    rr = _rerun()
    rec = rr.RecordingStream(application_id="dexforge", recording_id=recording)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for i, body in enumerate(episode.bodies):
        colour = OBJECT_COLOUR if i == episode.object_body else HAND_COLOUR
        for j, shape in enumerate(body["shapes"]):
            mesh = shape_mesh(shape)
            xf = np.asarray(shape["xform"], dtype=np.float32)
            entity = f"{_entity(i, body['body'])}/shape{j}"
            rec.log(entity, rr.Transform3D(translation=xf[:3], quaternion=rr.Quaternion(xyzw=xf[3:])),
                    static=True)
            rec.log(entity, rr.Mesh3D(vertex_positions=mesh.vertices.astype(np.float32),
                                      triangle_indices=mesh.faces.astype(np.uint32),
                                      albedo_factor=[c / 255 for c in colour]), static=True)
    rec.log("world/table", rr.Transform3D(translation=TABLE_CENTRE), static=True)  # cloud frame
    rec.log("world/goal", rr.Points3D([episode.goal], radii=0.015, colors=[(220, 30, 30)]),
            static=True)
    for t in range(episode.num_steps):
        rec.set_time(TIMELINE, sequence=t)
        for i, body in enumerate(episode.bodies):
            q = episode.body_q[t, i]
            rec.log(_entity(i, body["body"]),
                    rr.Transform3D(translation=q[:3], quaternion=rr.Quaternion(xyzw=q[3:])))
        if episode.cloud is not None:
            labels = np.clip(episode.cloud_label[t], 0, 1)
            rec.log("world/table/cloud", rr.Points3D(episode.cloud[t].astype(np.float32),
                                               colors=CLOUD_COLOURS[labels], radii=0.002))
        rec.log("metrics/success", rr.Scalars(float(episode.success[t])))
        rec.log("metrics/object_goal_distance",
                rr.Scalars(float(np.linalg.norm(episode.object_pos[t] - episode.goal))))
    rec.flush()
    rec.disconnect()
    return path
