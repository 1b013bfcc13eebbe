"""The explorer's Bayes-tree labels never overlap one another or another clique's node, and no
edge runs through one (issue 38: on the loop world the separator lists ran into each other
and the tree's edges crossed them)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dbnslam.explorer import StageExplorer  # noqa: E402


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_the_loop_worlds_bayes_tree_labels_are_readable_at_every_stage():
    explorer = StageExplorer("loop")
    labelled = 0
    for stage in range(0, 40, 3):
        explorer.go_to(stage)
        fig, ax = plt.subplots(figsize=(5.6, 4.4), layout="constrained")  # the page's panel
        explorer.draw_panel(ax, "bayes-tree")
        fig.canvas.draw()  # the final layout
        renderer = fig.canvas.get_renderer()
        labels = [t for t in ax.texts if t.get_text()]
        boxes = [t.get_window_extent(renderer) for t in labels]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                assert not _overlap(a, b), (stage, labels[boxes.index(a)].get_text())
        nodes = ax.collections[1]  # the clique nodes (after the edges)
        centres = ax.transData.transform(nodes.get_offsets())
        radii = (nodes.get_sizes() ** 0.5 / 2) * fig.dpi / 72
        for t, box in zip(labels, boxes, strict=True):
            owner = ax.transData.transform(t.xy)
            for (x, y), r in zip(centres, radii, strict=True):
                if abs(x - owner[0]) < 1e-6 and abs(y - owner[1]) < 1e-6:
                    continue  # its own node, above it
                assert not (box.x0 < x + r and x - r < box.x1 and box.y0 < y + r
                            and y - r < box.y1), (stage, t.get_text())  # fmt: skip
            assert t.get_bbox_patch().get_facecolor()[:3] == (1.0, 1.0, 1.0)  # edges hidden
        labelled += bool(labels) and "hidden" not in ax.get_title()
        plt.close(fig)
    assert labelled >= 5  # labels were drawn, not just avoided
