"""THO's evaluation metrics: the field's CD_h, CD_o, CD_c, V2V, Acc_h, Acc_o (paper Sec. 4.1).

Plain functions (for notebooks): :func:`sample_surface` / :func:`surface_uniforms`
(area-uniform surface samples), :func:`chamfer_distance` (exact), :func:`similarity_procrustes`,
:func:`v2v_error`, :func:`acceleration_error`, the protocols :func:`align_sequence`, and
:func:`evaluate_sequence` (all metrics of one sequence; :func:`frame_uniforms` reproduces its
surface samples). torchmetrics classes (DDP-correct):
:class:`HOIMetrics` (all six, per-sequence and per-category tables) and the single metrics
:class:`CDHuman`, :class:`CDObject`, :class:`CDCombined`, :class:`V2VObject`, :class:`AccHuman`,
:class:`AccObject`. The recipe's ``eval:`` section is a :class:`MetricsConfig`.
"""

from __future__ import annotations

from .alignment import PROTOCOLS, acceleration_segments, align_sequence, alignment_windows, fit_alignment
from .chamfer import chamfer_distance, nearest_neighbor_distances
from .config import MetricsConfig
from .hoi_metrics import AccHuman, AccObject, CDCombined, CDHuman, CDObject, HOIMetrics, V2VObject
from .procrustes import SimilarityTransform, similarity_procrustes
from .sampling import face_areas, sample_surface, surface_uniforms
from .sequence import CM_PER_M, METRIC_KEYS, MetricInputError, SequenceErrors, evaluate_sequence, frame_uniforms
from .vertex_errors import acceleration_error, second_difference, v2v_error

__all__ = [
    "PROTOCOLS",
    "CM_PER_M",
    "METRIC_KEYS",
    "AccHuman",
    "AccObject",
    "CDCombined",
    "CDHuman",
    "CDObject",
    "HOIMetrics",
    "MetricInputError",
    "MetricsConfig",
    "SequenceErrors",
    "SimilarityTransform",
    "V2VObject",
    "acceleration_error",
    "acceleration_segments",
    "align_sequence",
    "alignment_windows",
    "chamfer_distance",
    "evaluate_sequence",
    "face_areas",
    "fit_alignment",
    "frame_uniforms",
    "nearest_neighbor_distances",
    "sample_surface",
    "second_difference",
    "similarity_procrustes",
    "surface_uniforms",
    "v2v_error",
]
