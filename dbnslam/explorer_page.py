"""The stage explorer as one static, offline page: every stage precomputed, no kernel.

``write_explorer_page("dissertation", "explorer.html")`` (or ``dbnslam explore``) steps
:class:`~dbnslam.explorer.StageExplorer` through every stage of a world and writes one HTML file
with previous / next buttons and a slider over initialize / predict / associate / update.  Each
stage shows the DBN of the stage (directed, moralized or eliminated, chosen on the page), the
scene with its 95 % ellipses, the labelled covariance and normalized information of the state,
and GTSAM's factor graph and Bayes tree of the same prefix, drawn by the same functions as the
notebook explorer.  The state after each stage (``mean`` ``(n,)``, ``cov`` ``(n, n)``, global
frame, robot then landmarks ``landmark_ids``) is embedded in the page's JSON block: it is the
state :class:`~dbnslam.ekf.Stepper` computes, bit for bit.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import matplotlib.pyplot as plt

from . import datasets
from .errors import InvalidArgument
from .explorer import WORLDS as SHORT
from .explorer import StageExplorer
from .owned import file_problem, write_unit
from .progress import progress_bar
from .text import printable
from .webpage import embedded_png, page

__all__ = ["MAX_STAGES", "explorer_stages", "write_explorer_page"]

#: The most stages one page holds (each stage is eight images): beyond it, ``steps`` shortens
#: the world.
MAX_STAGES = 160

#: The panels on the page, in order; ``dbn`` is drawn three ways.
_DBN_VIEWS = ("directed", "moral", "eliminated")
_PANELS = ("scene", "covariance", "information", "factor-graph", "bayes-tree")


def _world(world, steps: int | None, seed: int):
    """The dataset of ``world``: a Dataset as given; a simulated world with ``seed`` (by
    default as long as the notebook explorer shows it: :data:`dbnslam.explorer.WORLDS`); or
    one of the explorer's own worlds (``dissertation-8``)."""
    if isinstance(world, datasets.Dataset):
        data = world
    elif world in datasets.WORLDS:
        data = datasets.simulate(world, seed=seed)
        if steps is None and world in SHORT:
            steps = min(SHORT[world]().num_steps, data.num_steps)
    elif world in SHORT:
        if seed != 0:
            raise InvalidArgument(f"explorer page: world {world!r} has one seed (0), not {seed}")
        data = SHORT[world]()
    else:
        known = sorted(set(datasets.WORLDS) | set(SHORT))
        raise InvalidArgument(f"explorer page: unknown world {world!r}; choose from {known}")
    if steps is not None:
        if (
            isinstance(steps, bool)
            or not isinstance(steps, int)
            or not 1 <= steps <= data.num_steps
        ):
            raise InvalidArgument(
                f"explorer page: steps must be a whole number in 1..{data.num_steps}, got {steps!r}"
            )
        data = data.prefix(steps)
    return data


def explorer_stages(world="dissertation", steps: int | None = None, seed: int = 0, progress=None):
    """``(data, stages)``: the dataset of ``world`` (a simulated world's name or a Dataset;
    ``steps``: only its steps ``0..steps``) and its every stage as a dict: ``index``, ``stage``,
    ``step``, ``title``, ``landmark_ids``, ``mean`` ``(n,)``, ``cov`` ``(n, n)`` (lists; global
    frame) and ``images`` (PNG data URLs by panel name)."""
    data = _world(world, steps, seed)
    explorer = StageExplorer(data)
    if explorer.num_stages > MAX_STAGES:
        raise InvalidArgument(
            f"explorer page: {data.name} has {explorer.num_stages} stages, more than one page "
            f"holds ({MAX_STAGES}); pass steps (--steps) to explore its first poses"
        )
    stages = []
    with progress_bar(explorer.num_stages, f"stages of {data.name}", progress, "stage") as bar:
        for i in range(explorer.num_stages):
            view = explorer.go_to(i)
            images = {}
            for name in [f"dbn-{v}" for v in _DBN_VIEWS] + list(_PANELS):
                fig, ax = plt.subplots(figsize=(5.6, 4.4), layout="constrained")
                explorer.draw_panel(ax, name)
                images[name] = embedded_png(fig, dpi=90)
            stages.append(
                {
                    "index": i,
                    "stage": str(view.stage),
                    "step": int(view.step),
                    "title": explorer.title(),
                    "landmark_ids": [int(j) for j in view.landmark_ids],
                    "mean": [float(v) for v in view.joint.mean],
                    "cov": [[float(v) for v in row] for row in view.joint.cov],
                    "images": images,
                }
            )
            bar.update()
    return data, stages


def write_explorer_page(
    world="dissertation",
    out: str | os.PathLike = "explorer.html",
    steps: int | None = None,
    seed: int = 0,
    progress=None,
) -> Path:
    """Write the offline stage explorer of ``world`` to ``out`` (one HTML file, atomically;
    a file the toolkit did not write is refused); returns its path."""
    out = Path(out)
    if (why := file_problem(out, "explorer")) is not None:  # before the work
        raise InvalidArgument(f"{out}: {why}; refusing to write it (choose another --out)")
    data, stages = explorer_stages(world, steps, seed, progress)
    body = _BODY.format(name=html.escape(printable(data.name)), last=len(stages) - 1)
    text = page(f"dbnslam stage explorer: {data.name}", body, {"stages": stages}, _SCRIPT, _CSS)
    (written,) = write_unit([(out, text, "explorer")], InvalidArgument)
    return written


_BODY = """<h1>EKF-SLAM stage by stage: {name}</h1>
<p class="note">Wang (2004) section 2.2: each step predicts (eqs. 2.20-2.22), associates, updates
(2.23-2.29) and initializes new landmarks (2.16-2.19). Left: the DBN of the stage; then the scene
with 95 % ellipses, the state's covariance and normalized information (robot first, landmarks in
order of first sighting), and GTSAM's factor graph and Bayes tree of the same prefix.</p>
<div class="controls">
<button id="previous">&larr; previous</button>
<input type="range" id="slider" min="0" max="{last}" value="0" step="1" aria-label="stage">
<button id="next">next &rarr;</button>
<span id="title"></span>
<label>DBN <select id="dbn-view">
<option value="directed">directed</option><option value="moral">moralized</option>
<option value="eliminated" selected>eliminated</option></select></label>
</div>
<div class="grid">
<img id="panel-dbn" alt="DBN of the stage">
<img id="panel-scene" alt="scene with 95 % ellipses">
<img id="panel-covariance" alt="covariance">
<img id="panel-information" alt="normalized information">
<img id="panel-factor-graph" alt="factor graph of the prefix">
<img id="panel-bayes-tree" alt="Bayes tree of the prefix">
</div>
<h2>State after this stage</h2>
<table id="state"></table>"""

_CSS = """
.grid { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 6px; }
.grid img { width: 100%; border: 1px solid #ddd; }
#slider { width: 22em; }
"""

_SCRIPT = """
const data = JSON.parse(document.getElementById('dbnslam-data').textContent);
const stages = data.stages;
const slider = document.getElementById('slider');
const view = document.getElementById('dbn-view');
function names(s) {
  const out = ['x', 'y', '\\u03b8'];
  for (const j of s.landmark_ids) { out.push('m' + j + '.x', 'm' + j + '.y'); }
  return out;
}
function show(i) {
  const s = stages[i];
  slider.value = i;
  document.getElementById('title').textContent = s.title;
  document.getElementById('panel-dbn').src = s.images['dbn-' + view.value];
  for (const p of ['scene', 'covariance', 'information', 'factor-graph', 'bayes-tree']) {
    document.getElementById('panel-' + p).src = s.images[p];
  }
  const table = document.getElementById('state');  // built as text: no markup from the data
  table.replaceChildren();
  const head = document.createElement('tr');
  for (const h of ['state', 'mean', 'standard deviation']) {
    const th = document.createElement('th');
    th.textContent = h;
    head.appendChild(th);
  }
  table.appendChild(head);
  names(s).forEach((n, r) => {
    const tr = document.createElement('tr');
    const sd = Math.sqrt(Math.max(s.cov[r][r], 0));
    for (const v of [n, s.mean[r].toPrecision(6), sd.toPrecision(4)]) {
      const td = document.createElement('td');
      td.textContent = v;
      tr.appendChild(td);
    }
    table.appendChild(tr);
  });
  document.getElementById('previous').disabled = i === 0;
  document.getElementById('next').disabled = i === stages.length - 1;
}
slider.addEventListener('input', () => show(Number(slider.value)));
view.addEventListener('change', () => show(Number(slider.value)));
document.getElementById('previous').addEventListener('click',
  () => show(Math.max(Number(slider.value) - 1, 0)));
document.getElementById('next').addEventListener('click',
  () => show(Math.min(Number(slider.value) + 1, stages.length - 1)));
document.addEventListener('keydown', (e) => {
  if (e.target === slider) { return; }  // the slider moves itself
  if (e.key === 'ArrowRight') { document.getElementById('next').click(); }
  if (e.key === 'ArrowLeft') { document.getElementById('previous').click(); }
});
show(0);
"""
