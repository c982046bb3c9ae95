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

from tho.lazy import attach

# imported on first use: a light submodule (e.g. the configs) must not import torch through here
__getattr__, __dir__, __all__ = attach(__name__, {
    "alignment": ["PROTOCOLS", "acceleration_segments", "align_sequence", "alignment_windows", "fit_alignment"],
    "chamfer": ["chamfer_distance", "nearest_neighbor_distances"],
    "config": ["MetricsConfig"],
    "hoi_metrics": ["AccHuman", "AccObject", "CDCombined", "CDHuman", "CDObject", "HOIMetrics", "V2VObject"],
    "procrustes": ["SimilarityTransform", "similarity_procrustes"],
    "sampling": ["face_areas", "sample_surface", "surface_uniforms"],
    "sequence": ["CM_PER_M", "METRIC_KEYS", "MetricInputError", "SequenceErrors", "evaluate_sequence", "frame_uniforms"],
    "vertex_errors": ["acceleration_error", "second_difference", "v2v_error"],
})
