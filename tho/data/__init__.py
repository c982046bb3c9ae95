"""THO's data side: sequence records, object templates, crops, clip datasets and datamodules.

Dataset plugins (``tho_plugins.datamodules``) turn an on-disk layout into
:class:`SequenceRecord` s; everything after that is shared: :class:`ClipDataset` reads frames and
masks, takes the human prior and makes the interaction-centric crops (paper Sec. 3.1),
:func:`collate` builds the batch of ``docs/ARCHITECTURE.md``, :class:`THODataModule` wires it
into Lightning.
"""

from .check import DatasetReport, SequenceStats, check_dataset
from .collate import collate
from .config import CropConfig, DataConfig
from .crop import crop_affine, crop_box, crop_frame
from .datamodule import THODataModule
from .dataset import ClipDataset
from .objects import ObjectCategory, ObjectTemplate, define_category, farthest_point_sampling
from .record import GroundTruth, SequenceRecord
from .sampler import RandomClipSampler
from .splits import Split, read_split

__all__ = [
    "ClipDataset",
    "CropConfig",
    "DataConfig",
    "DatasetReport",
    "GroundTruth",
    "ObjectCategory",
    "ObjectTemplate",
    "RandomClipSampler",
    "SequenceRecord",
    "SequenceStats",
    "Split",
    "THODataModule",
    "check_dataset",
    "collate",
    "crop_affine",
    "crop_box",
    "crop_frame",
    "define_category",
    "farthest_point_sampling",
    "read_split",
]
