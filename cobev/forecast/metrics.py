"""Segmentation metrics of forecasts against true future observations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.classes import NUM_CLASSES, BevClass


def confusion(pred: np.ndarray, target: np.ndarray, num_classes: int = NUM_CLASSES) -> np.ndarray:
    """(C, C) int64 counts, rows = true class, columns = predicted class."""
    idx = target.astype(np.int64).ravel() * num_classes + pred.astype(np.int64).ravel()
    return np.bincount(idx, minlength=num_classes * num_classes).reshape(num_classes, num_classes)


@dataclass(frozen=True)
class SegMetrics:
    """Metrics from a confusion matrix (classes EMPTY, OCCUPIED, SHADOW, OUT_OF_RANGE).

    Attributes:
        iou: (C,) per-class intersection over union (NaN for a class absent from both).
        pixel_accuracy: share of cells classified right.
        mean_class_accuracy: mean over present classes of per-class recall.
        confusion: (C, C) counts, rows = truth.
    """

    iou: np.ndarray
    pixel_accuracy: float
    mean_class_accuracy: float
    confusion: np.ndarray

    @classmethod
    def from_confusion(cls, cm: np.ndarray) -> SegMetrics:
        cm = np.asarray(cm, dtype=np.int64)
        tp = np.diag(cm).astype(np.float64)
        truth = cm.sum(axis=1).astype(np.float64)
        predicted = cm.sum(axis=0).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            iou = tp / (truth + predicted - tp)
            recall = tp / truth
        total = cm.sum()
        return cls(
            iou=iou,
            pixel_accuracy=float(tp.sum() / total) if total else float("nan"),
            mean_class_accuracy=float(np.nanmean(recall)) if np.any(truth > 0) else float("nan"),
            confusion=cm,
        )

    def as_dict(self) -> dict:
        out = {f"iou_{c.name.lower()}": float(self.iou[c]) for c in BevClass}
        out["mean_iou"] = float(np.nanmean(self.iou))
        out["pixel_accuracy"] = self.pixel_accuracy
        out["mean_class_accuracy"] = self.mean_class_accuracy
        return out


def occupied_iou(cm: np.ndarray) -> float:
    """OCCUPIED intersection over union of a (C, C) confusion matrix (NaN if absent from both)."""
    cm = np.asarray(cm, dtype=np.int64)
    o = int(BevClass.OCCUPIED)
    union = cm[o, :].sum() + cm[:, o].sum() - cm[o, o]
    return float(cm[o, o] / union) if union else float("nan")
