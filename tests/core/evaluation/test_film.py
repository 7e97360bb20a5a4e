"""The per-case Stage 2 GIF."""

from __future__ import annotations

import numpy as np

from rodforesight.core.evaluation.report import write_film
from rodforesight.core.rollout.runner import EpisodeResult


def test_one_gif_frame_per_decision(tmp_path):
    from PIL import Image

    r = EpisodeResult("c", "aisi304", stage1_success=True, handoff_true_g=[0.4, 0.1, -2.0, 0.5, 0.2])
    for i in range(3):
        r.snapshots.setdefault("film", []).append({v: np.full((16, 16), i, np.uint8) for v in ("side", "wrist")})
        path = [[0.4 - 0.1 * (4 * i + j), 0.1, -2.0 + j, 0, 0] for j in range(1, 5)]
        r.decisions.append({"control": 4 * i, "chosen": i, "executed": 4, "actual_path": path,
                            "predicted_path": [[p[0] + 0.05, *p[1:]] for p in path]})
    out = write_film(r, tmp_path / "c.gif", np.array([(0, 0, 0), (200, 0, 0), (0, 200, 0)]))
    im = Image.open(out)
    assert im.n_frames == 3
    assert write_film(EpisodeResult("d", "aisi304"), tmp_path / "d.gif", np.zeros((3, 3))) is None
