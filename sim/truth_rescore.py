"""Truth boxes of stores written before they were stored (docs/metrics.md#truth-boxes).

The ``imaged`` box comes from the stored coverage (:func:`sim.truth_boxes.imaged_boxes`);
the ``body`` box from the stored scenario's geometry, here, without rendering.
"""
from __future__ import annotations

import numpy as np

from . import flight, targets
from .pipeline import _rig_rotation
from .camera import Camera
from .truth_boxes import min_area_box


def body_boxes_from_scenario(scn, seed: int, times_s, look_at_m=None) -> np.ndarray:
    """``body`` boxes (N, 4, 2) [px] recomputed from the stored scenario's geometry.

    For stores written before the body box was stored: the target's pose at each frame's
    mid-time ``times_s`` (N,) [s] from its flight (seed ``seed``), its body parts placed
    as the renderer places them, projected with the sensor's camera. When the pointing
    moved (``look_at_m`` (N, 3) [m], e.g. a closed-loop store's ``servo_look_at_m``, or the
    flight's own pointing) the target is turned about the sensor as the renderer turns it
    (:class:`sim.pipeline.FrameSimulator`). No rendering; the same numbers the renderer's
    truth gives, since the body's vertices are the same.
    """
    target = targets.from_config(scn.target)
    traj = flight.trajectory(scn, seed=int(seed))
    cam = Camera.from_sensor(scn.sensor)
    s = np.asarray(scn.sensor.position_m, float)
    out = []
    for i, t in enumerate(np.asarray(times_s, float)):
        pose = traj.pose(float(t))
        m = np.array(pose.matrix, float)
        look = np.asarray(pose.look_at_m if look_at_m is None else look_at_m[i], float)
        if not np.allclose(look, scn.sensor.look_at_m):
            rig = np.eye(4)
            rig[:3, :3] = _rig_rotation(scn.sensor, look)
            rig[:3, 3] = s - rig[:3, :3] @ s
            m = rig @ m
        verts = [(T[:3, :3] @ p.mesh.vertices.T).T + T[:3, 3]
                 for (p, T), b in zip(target.placed(float(t), m), target.body) if b]
        out.append(min_area_box(cam.project(np.concatenate(verts))[0]))
    return np.stack(out) if out else np.zeros((0, 4, 2))
