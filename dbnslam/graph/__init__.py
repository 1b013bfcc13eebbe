"""The same DBN for GTSAM: factor graph, batch and incremental smoothers, global marginals.

>>> import dbnslam as ds
>>> result = ds.graph.smooth(ds.datasets.load("dissertation"), method="batch")
>>> result.final.cov.shape
(7, 7)
"""

from ..errors import GraphError
from .bayes_tree import BAYES_TREE_ORDERINGS, bayes_tree, bayes_tree_top, factor_graph
from .build import (
    build,
    check_determined,
    explain_indeterminant,
    key_name,
    measurement_landmarks,
    step_factors,
)
from .dbn import StageGraph, dbn, ekf_stage_graphs, eliminate, hidden_moral_graph, moralize
from .elimination import elimination_table
from .factors import (
    L,
    X,
    is_pose,
    key_dim,
    noise_model,
    register_factor,
    relative_position_factor,
    sighting_factor,
)
from .frames import global_to_tangent, tangent_to_global
from .information import information_pattern
from .information_bound import smoothing_bound
from .levenberg import LMResult, levenberg_marquardt
from .params import (
    BatchFixedLagParams,
    BatchParams,
    FixedLagParams,
    ISAM2Params,
    PrefixBatchParams,
)
from .result import SmootherResult
from .smooth import METHODS, smooth
from .whitened import trajectory_nees

__all__ = [
    "trajectory_nees",
    "BAYES_TREE_ORDERINGS",
    "METHODS",
    "BatchParams",
    "BatchFixedLagParams",
    "FixedLagParams",
    "ISAM2Params",
    "PrefixBatchParams",
    "GraphError",
    "L",
    "LMResult",
    "SmootherResult",
    "StageGraph",
    "X",
    "bayes_tree",
    "bayes_tree_top",
    "build",
    "check_determined",
    "explain_indeterminant",
    "dbn",
    "ekf_stage_graphs",
    "eliminate",
    "factor_graph",
    "elimination_table",
    "global_to_tangent",
    "hidden_moral_graph",
    "information_pattern",
    "is_pose",
    "key_dim",
    "key_name",
    "levenberg_marquardt",
    "measurement_landmarks",
    "moralize",
    "noise_model",
    "register_factor",
    "relative_position_factor",
    "sighting_factor",
    "smooth",
    "smoothing_bound",
    "step_factors",
    "tangent_to_global",
]
