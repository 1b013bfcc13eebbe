"""Bearing-only SLAM's lesson, drawn from the EKF's own numbers: one landmark of the loop world
(1 degree bearings) from its first bearing, a ray with no depth, through its bearings waiting in
clones of the poses they were taken at, to the step their rays cross at the parallax test and
it joins the map with its ellipse (``dbnslam.scenes.bearing_only_figure``).  Draws
``docs/bearing_only.png``.

``python docs/bearing_only.py`` (a few seconds).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from dbnslam import datasets  # noqa: E402
from dbnslam.scenes import bearing_only_figure  # noqa: E402

if __name__ == "__main__":
    data = datasets.simulate("loop", sensor="bearing", seed=0)
    fig = bearing_only_figure(data, landmark=16)
    fig.savefig(Path(__file__).with_name("bearing_only.png"), dpi=90)
