"""Learning of HFA transitions: HiTAB's decision tree and 1-nearest neighbour, as pure numpy.

One model is fitted per HFA state, from that state's samples to the next state, and evaluated
over a whole batch of agents at once; `sample_classes` turns the predicted distributions into
next states from engine-supplied uniforms.
"""

from __future__ import annotations

from swarm_agent.learning.knn import KnnModel, fit_knn
from swarm_agent.learning.model import (
    FeatureKind,
    Model,
    ModelError,
    model_from_arrays,
    sample_classes,
    wrap_angle,
)
from swarm_agent.learning.tree import TreeModel, fit_tree

__all__ = [
    "FeatureKind",
    "KnnModel",
    "Model",
    "ModelError",
    "TreeModel",
    "fit_knn",
    "fit_tree",
    "model_from_arrays",
    "sample_classes",
    "wrap_angle",
]
