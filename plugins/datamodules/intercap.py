"""``intercap``: the InterCap dataset (Huang et al. 2022; paper Sec. 4.1, VisTracker's split).

Layout (FORMATS.md): frames ``RGBD_Images/<sub>/<obj>/Seg_<k>/Frames_Cam<c>/color/<frame>.jpg``
with masks ``.../Frames_Cam<c>/mask/<frame>_human.png`` and ``<frame>_object.png``; SMPL-X fits
``Res/<sub>/<obj>/Seg_<k>/res_2.pkl`` (``global_orient``, ``body_pose (T, 63)``, ``betas``,
``transl``, 12-component hand PCA ``left_hand_pose`` / ``right_hand_pose``, object ``ob_pose``
(axis-angle) and ``ob_trans``), as arrays over frames or as one dict per frame; calibration
``Data/calibration_third/Color.json`` (camera 1) and ``Color_<c>.json`` with ``f``, ``c`` and
the world -> camera ``R`` (rotation vector), ``T``; object templates ``objs/<id>.ply``.

What the reader does: sequences are ``<sub>_<obj>_Seg_<k>``; the test split is subjects 09 and
10 (``test_subjects``), the rest train, unless a split file is given. A frame's fit is the row
of its number. Ground truth goes from the world into camera ``camera``'s frame; the templates are
not centred in the files, so they are centred (``tho.data.ObjectTemplate.offset``) and the offset
is folded into the translation: ``T_centred = T + R @ offset``. Hand poses are expanded from the
PCA with the SMPL-X model's hand components (from the body model's folder). Frames without a fit
or a mask are skipped and counted. Lens distortion is ignored.
"""

from __future__ import annotations

import json
import os
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from tho.data.body import params_to_frame
from tho.data.check import DatasetReport, SequenceStats, check_templates, log_summary
from tho.data.config import DataConfig
from tho.data.datamodule import THODataModule
from tho.data.record import GroundTruth, SequenceRecord
from tho.data.splits import read_split
from tho.geometry import np_axis_angle_to_matrix
from tho.registry import make_config, register

from ..objects.intercap import CATEGORIES

# InterCap's subjects (the release's subject list)
SUBJECT_GENDERS = {
    1: "male",
    2: "male",
    3: "female",
    4: "male",
    5: "male",
    6: "female",
    7: "female",
    8: "female",
    9: "male",
    10: "male",
}
FIT_KEYS = ("global_orient", "body_pose", "betas", "transl", "ob_pose", "ob_trans")


def _default_test_subjects() -> list[int]:
    return [9, 10]


@dataclass
class InterCapConfig(DataConfig):
    """Where the InterCap tree is and how to read it (paths relative to ``root`` unless absolute)."""

    root: str = ""
    camera: int = 1
    images_dir: str = "RGBD_Images"
    fits_dir: str = "Res"
    fit_file: str = "res_2.pkl"
    calib_dir: str = "Data/calibration_third"
    image_size: tuple[int, int] = (1920, 1080)
    test_subjects: list[int] = field(default_factory=_default_test_subjects)
    split: str = ""
    hand_flat_mean: bool = False
    min_frames: int = 8


def _number(name: str) -> Optional[int]:
    digits = re.sub(r"\D", "", name)
    return int(digits) if digits else None


def _stack_fits(data, path: Path) -> dict[str, np.ndarray]:
    """A fit file as arrays over frames (it may hold one dict per frame)."""
    if isinstance(data, (list, tuple)):
        if not data or not isinstance(data[0], dict):
            raise ValueError(f"{path}: expected a dict of arrays or a list of per-frame dicts")
        data = {k: np.stack([np.asarray(d[k]).reshape(-1) for d in data]) for k in data[0]}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a dict of arrays, got {type(data).__name__}")
    missing = [k for k in FIT_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path} has no {missing} (it has {sorted(data)}); expected {list(FIT_KEYS)}")
    return {k: np.asarray(v, dtype=np.float32) for k, v in data.items() if np.asarray(v).dtype != object}


class InterCapReader:
    """Reads an InterCap tree into :class:`SequenceRecord` s."""

    def __init__(
        self,
        cfg: InterCapConfig,
        body_model=None,
        template_offset: Optional[Callable[[str], np.ndarray]] = None,
        hand_components: Optional[Callable[[str], Optional[dict]]] = None,
    ):
        if not cfg.root:
            raise ValueError(
                "data.root is empty: set it to the InterCap folder (with RGBD_Images/, Res/, objs/, Data/)"
            )
        self.cfg = cfg
        self.root = Path(cfg.root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"data.root {self.root} is not a folder")
        self.body_model = body_model
        self.template_offset = template_offset
        self.hand_components = hand_components

    def path(self, p: str) -> Path:
        return Path(p) if os.path.isabs(p) else self.root / p

    def calibration(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K ``[3, 3]`` and world -> camera ``(R [3, 3], T [3])`` of ``camera``."""
        c = self.cfg.camera
        path = self.path(self.cfg.calib_dir) / ("Color.json" if c == 1 else f"Color_{c}.json")
        if not path.is_file():
            raise FileNotFoundError(f"InterCap calibration of camera {c} not found: {path}")
        data = json.loads(path.read_text())
        try:
            (fx, fy), (cx, cy) = data["f"], data["c"]
            R = np_axis_angle_to_matrix(np.asarray(data["R"], dtype=np.float32).reshape(3))
            T = np.asarray(data["T"], dtype=np.float32).reshape(3)
        except (KeyError, ValueError, TypeError) as exc:
            raise ValueError(
                f"{path}: expected 'f' (fx, fy), 'c' (cx, cy), 'R' (rotation vector), 'T': {exc}"
            ) from None
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float32)
        return K, R, T

    # ------------------------------------------------------------------ sequences
    def available(self) -> list[str]:
        images = self.path(self.cfg.images_dir)
        if not images.is_dir():
            raise FileNotFoundError(f"InterCap image folder not found: {images}")
        out = []
        for sub in sorted(d for d in images.iterdir() if d.is_dir()):
            for obj in sorted(d for d in sub.iterdir() if d.is_dir()):
                out += [
                    f"{sub.name}_{obj.name}_{seg.name}"
                    for seg in sorted(obj.iterdir())
                    if seg.is_dir() and seg.name.startswith("Seg")
                ]
        return out

    @staticmethod
    def parse(seq: str) -> tuple[str, str, str]:
        sub, obj, seg = seq.split("_", 2)
        return sub, obj, seg

    def split_names(self, split: str) -> list[str]:
        available = self.available()
        if self.cfg.split:
            return read_split(self.path(self.cfg.split)).names(split, available)
        test = set(self.cfg.test_subjects)
        return [s for s in available if (_number(self.parse(s)[0]) in test) == (split == "test")]

    def category(self, seq: str) -> str:
        obj = self.parse(seq)[1]
        key = f"{_number(obj):02d}" if _number(obj) is not None else obj
        if key not in CATEGORIES:
            raise ValueError(f"sequence {seq}: unknown InterCap object {obj!r}; expected one of {sorted(CATEGORIES)}")
        return CATEGORIES[key]

    def gender(self, seq: str) -> str:
        sub = _number(self.parse(seq)[0])
        if sub not in SUBJECT_GENDERS:
            raise ValueError(f"sequence {seq}: unknown InterCap subject {self.parse(seq)[0]!r}")
        return SUBJECT_GENDERS[sub]

    def fits(self, seq: str) -> dict[str, np.ndarray]:
        sub, obj, seg = self.parse(seq)
        path = self.path(self.cfg.fits_dir) / sub / obj / seg / self.cfg.fit_file
        if not path.is_file():
            raise FileNotFoundError(f"InterCap fits of {seq} not found: {path}")
        try:
            with open(path, "rb") as f:
                data = pickle.load(f, encoding="latin1")  # the user's own annotation file
        except (pickle.UnpicklingError, EOFError, OSError) as exc:
            raise ValueError(f"cannot read {path}: {exc}") from exc
        return _stack_fits(data, path)

    def scan(self, seq: str, *, with_gt: bool = True) -> tuple[list[SequenceRecord], SequenceStats]:
        stats = SequenceStats(seq)
        sub, obj, seg = self.parse(seq)
        cam_dir = self.path(self.cfg.images_dir) / sub / obj / seg / f"Frames_Cam{self.cfg.camera}"
        color, masks = cam_dir / "color", cam_dir / "mask"
        if not color.is_dir():
            raise FileNotFoundError(f"InterCap frames of {seq}, camera {self.cfg.camera}, not found: {color}")
        frames = sorted(p.stem for p in color.iterdir() if p.suffix.lower() == ".jpg")
        stats.frames = len(frames)
        mask_files = set(os.listdir(masks)) if masks.is_dir() else set()
        fits = self.fits(seq)
        n_fit = len(fits["transl"])
        keep, rows, mask_paths = [], [], []
        for pos, stem in enumerate(frames):
            row = int(stem) if stem.isdigit() else pos
            if row >= n_fit:
                stats.skip("unregistered frame")
                continue
            names = []
            for kind in ("human", "object"):
                name = next(
                    (f"{stem}_{kind}{ext}" for ext in (".png", ".jpg") if f"{stem}_{kind}{ext}" in mask_files), None
                )
                names.append(name)
            if names[0] is None or names[1] is None:
                stats.skip("no human mask" if names[0] is None else "no object mask")
                continue
            keep.append(pos)
            rows.append(row)
            mask_paths.append(names)
        stats.registered = min(n_fit, len(frames))
        if len(keep) < self.cfg.min_frames:
            stats.skip("short part", len(keep))
            return [], stats
        K, R, T = self.calibration()
        category, gender = self.category(seq), self.gender(seq)
        record = SequenceRecord(
            name=seq,
            category=category,
            gender=gender,
            frame_ids=[frames[p] for p in keep],
            image_paths=[str(color / f"{frames[p]}.jpg") for p in keep],
            human_mask_paths=[str(masks / m[0]) for m in mask_paths],
            object_mask_paths=[str(masks / m[1]) for m in mask_paths],
            K=K,
            image_size=tuple(self.cfg.image_size),
            template_root=str(self.root),
            source_index=np.asarray(keep),
            num_source_frames=len(frames),
            gt=self._ground_truth(fits, np.asarray(rows), category, gender, R, T) if with_gt else None,
            view=f"cam{self.cfg.camera}",
        )
        stats.usable, stats.parts = len(record), 1
        return [record], stats

    def _hands(self, fits: dict, rows: np.ndarray, gender: str) -> Optional[np.ndarray]:
        if "left_hand_pose" not in fits or "right_hand_pose" not in fits or self.hand_components is None:
            return None
        comps = self.hand_components(gender)
        if comps is None:
            return None
        out = []
        for side in ("l", "r"):
            pca = fits["left_hand_pose" if side == "l" else "right_hand_pose"][rows]
            full = pca if pca.shape[1] == 45 else pca @ comps[f"hands_components{side}"][: pca.shape[1]]
            if not self.cfg.hand_flat_mean:
                full = full + comps[f"hands_mean{side}"]
            out.append(full.reshape(len(rows), 15, 3))
        return np_axis_angle_to_matrix(np.concatenate(out, axis=1))

    def _ground_truth(self, fits, rows, category, gender, R_c, T_c) -> GroundTruth:
        n = len(rows)
        betas = fits["betas"]
        betas = (
            betas[rows]
            if betas.ndim == 2 and len(betas) > 1
            else np.broadcast_to(betas.reshape(-1), (n, betas.shape[-1]))
        )[:, :10]
        go = np_axis_angle_to_matrix(fits["global_orient"][rows].reshape(n, 3))
        body = np_axis_angle_to_matrix(fits["body_pose"][rows].reshape(n, 21, 3))
        if self.body_model is None:
            raise ValueError("reading InterCap ground truth needs the body model (the SMPL-X pelvis)")
        go, transl = params_to_frame(self.body_model, R_c, T_c, go, fits["transl"][rows].reshape(n, 3), betas, gender)
        obj_R = np_axis_angle_to_matrix(fits["ob_pose"][rows].reshape(n, 3))
        offset = self.template_offset(category) if self.template_offset is not None else np.zeros(3, np.float32)
        obj_T = fits["ob_trans"][rows].reshape(n, 3) + obj_R @ offset  # fold the template's centring in
        return GroundTruth(
            global_orient=go,
            body_pose=body,
            hand_pose=self._hands(fits, rows, gender),
            betas=betas,
            transl=transl,
            obj_R=R_c @ obj_R,
            obj_T=obj_T @ R_c.T + T_c,
        )

    def read(self, split: str) -> tuple[list[SequenceRecord], list[SequenceStats]]:
        records, stats = [], []
        for seq in self.split_names(split):
            try:
                recs, st = self.scan(seq)
            except FileNotFoundError as exc:
                recs, st = [], SequenceStats(seq, error=str(exc))
            records += recs
            stats.append(st)
        return records, stats

    def check(self) -> DatasetReport:
        report = DatasetReport(str(self.root), "intercap")
        try:
            self.calibration()
            names = self.available()
        except (FileNotFoundError, ValueError) as exc:
            report.problems.append(str(exc))
            return report
        categories = set()
        for seq in names:
            try:
                records, st = self.scan(seq, with_gt=False)
                categories.update(r.category for r in records)
            except (FileNotFoundError, ValueError) as exc:
                st = SequenceStats(seq, error=str(exc))
            report.sequences.append(st)
        check_templates(report, categories, self.root)
        return report


@register("datamodule", "intercap", config=InterCapConfig)
class InterCapDataModule(THODataModule):
    """InterCap (SMPL-X ground truth, one camera; test subjects 09 and 10)."""

    def __init__(self, cfg: InterCapConfig, *, body_model_cfg, seed: int = 0):
        super().__init__(cfg, body_model_cfg=body_model_cfg, seed=seed)
        self.stats: dict[str, list[SequenceStats]] = {}
        self._hands: dict[str, Optional[dict]] = {}

    def _hand_components(self, gender: str) -> Optional[dict]:
        """The SMPL-X model's hand PCA basis (``None`` when the file has none: flat hands)."""
        if gender not in self._hands:
            from tho.smpl_io import load_body_model_data

            data = load_body_model_data(self.body_model_cfg["model_dir"], "smplx", gender)
            keys = ("hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr")
            self._hands[gender] = {k: data[k] for k in keys} if all(k in data for k in keys) else None
        return self._hands[gender]

    def reader(self) -> InterCapReader:
        return InterCapReader(
            self.cfg,
            body_model=self.body_model,
            template_offset=lambda cat: self.object_template(cat).offset,
            hand_components=self._hand_components,
        )

    def read_split(self, split):
        records, stats = self.reader().read(split)
        self.stats[split] = stats
        log_summary(type(self).__name__, split, stats)
        return records

    @classmethod
    def check(cls, root: str, **options) -> DatasetReport:
        """Report on the InterCap tree at ``root`` (``options``: :class:`InterCapConfig` keys)."""
        cfg = make_config(InterCapConfig, {"root": root, **options}, "data")
        return InterCapReader(cfg).check()
