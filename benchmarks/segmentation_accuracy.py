"""How well the classical segmentation finds the objects, against the simulator's truth.

For each dataset scene at its start state (the sim service's first observation), the
classical backend (`services.perception.segment_classical`) labels the RGB-D frame twice:
with the table height the episode info gives, and with the table plane fitted. Its
segments are matched to the ground-truth objects (the observation's segmentation: ids > 0
are objects, 0 is table, bin, robot and background; objects with fewer than
`SEEN_MIN_PIXELS` pixels count as not seen and are left out) by the Hungarian method on
IoU; a pair with IoU >= `MATCH_IOU` is a match. Printed per mode: mean IoU of the matches,
mean IoU over all seen objects (0 for a missed one), over-segmentations (an object of
which two or more segments each hold >= `PIECE` of its pixels), under-segmentations (a
segment holding >= `PIECE` of each of two or more objects), objects and segments left
unmatched, stray pixels (pixels of a matched segment that show another object: a grasp
or a lift planned on such a segment meets that object's surface) and the time per frame
(median, p90). A bench-side check only: no policy sees
the truth.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.segmentation_accuracy [--limit N]``.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from protocol import messages as m
from services.common.visibility import SEEN_MIN_PIXELS
from services.perception.segment_classical import segment
from services.sim.service import SimConfig, SimService

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"
MATCH_IOU = 0.5  # a segment and an object with at least this IoU are the same instance
PIECE = 0.2  # a share of an object's pixels that makes a segment a piece of it


def overlaps(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel counts shared by every (object, segment) pair, and each one's size.

    Returns:
        (inter, object_px, segment_px): inter[i, j] pixels of object i in segment j, the
        objects and segments in increasing id order.
    """
    objects, truth_idx = np.unique(truth, return_inverse=True)
    segments, pred_idx = np.unique(pred, return_inverse=True)
    inter = np.zeros((len(objects), len(segments)), np.int64)
    np.add.at(inter, (truth_idx.ravel(), pred_idx.ravel()), 1)
    obj_px, seg_px = inter.sum(axis=1), inter.sum(axis=0)
    keep_o, keep_s = objects > 0, segments > 0  # drop the background row and column
    return inter[keep_o][:, keep_s], obj_px[keep_o], seg_px[keep_s]


@dataclass
class Tally:
    """Pooled counts of one mode over the scenes."""

    matched_iou: list[float] = field(default_factory=list)
    all_iou: list[float] = field(default_factory=list)
    over: int = 0
    under: int = 0
    missed: int = 0
    spurious: int = 0
    objects: int = 0
    segments: int = 0
    stray_px: int = 0
    matched_px: int = 0
    times_s: list[float] = field(default_factory=list)

    def add(self, pred: np.ndarray, truth: np.ndarray) -> str:
        """Score one frame; return its line of counts."""
        inter, obj_px, seg_px = overlaps(pred, truth)
        on_objects = inter.sum(axis=0)  # each segment's pixels on any object, seen or not
        seen = obj_px >= SEEN_MIN_PIXELS
        inter, obj_px = inter[seen], obj_px[seen]
        iou = inter / (obj_px[:, None] + seg_px[None, :] - inter)
        rows, cols = linear_sum_assignment(-iou) if iou.size else ([], [])
        good = [(r, c) for r, c in zip(rows, cols, strict=True) if iou[r, c] >= MATCH_IOU]
        best = np.zeros(len(obj_px))
        for r, c in good:
            best[r] = iou[r, c]
        pieces = inter >= PIECE * obj_px[:, None]
        over = int((pieces.sum(axis=1) >= 2).sum())
        under = int((pieces.sum(axis=0) >= 2).sum())
        for r, c in good:
            self.matched_px += int(seg_px[c])
            self.stray_px += int(on_objects[c] - inter[r, c])
        self.matched_iou += [float(iou[r, c]) for r, c in good]
        self.all_iou += best.tolist()
        self.over, self.under = self.over + over, self.under + under
        self.missed += len(obj_px) - len(good)
        self.spurious += len(seg_px) - len(good)
        self.objects, self.segments = self.objects + len(obj_px), self.segments + len(seg_px)
        return f"{len(obj_px)}/{len(seg_px)}/{len(good)} {best.mean():.2f} {over}/{under}"

    def summary(self) -> str:
        t = np.asarray(self.times_s) * 1000
        return (
            f"{self.objects} objects, {self.segments} segments; "
            f"mean IoU matched {np.mean(self.matched_iou):.3f} ({len(self.matched_iou)}), "
            f"all objects {np.mean(self.all_iou):.3f}; over-seg {self.over}, "
            f"under-seg {self.under}; unmatched objects {self.missed}, "
            f"segments {self.spurious}; stray pixels {self.stray_px} "
            f"({100 * self.stray_px / max(self.matched_px, 1):.2f}% of matched segments'); "
            f"time/frame median {np.median(t):.0f} ms, "
            f"p90 {np.percentile(t, 90):.0f} ms"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    parser.add_argument("--scenes", type=Path, default=SCENES, help="folder of clutter_*.json")
    args = parser.parse_args()
    paths = sorted(args.scenes.glob("clutter_*.json"))[: args.limit]
    print(f"load average {os.getloadavg()[0]:.2f}; {len(paths)} scenes")
    print("scene  known table: objects/segments/matched meanIoU over/under  |  fitted plane")
    modes = {"known table height": Tally(), "fitted table plane": Tally()}
    for path in paths:
        sim = SimService(SimConfig(scene=str(path)))
        obs = sim.observe(m.ObserveRequest())
        table_z = sim.episode_info(m.EpisodeInfoRequest()).table_z_m
        sim.close()
        line = [path.stem]
        for tally, z in zip(modes.values(), (table_z, None), strict=True):
            t0 = time.perf_counter()
            labels = segment(obs.rgb, obs.depth_m, obs.camera.K, obs.camera.T_world_camera, z)
            tally.times_s.append(time.perf_counter() - t0)
            line.append(tally.add(labels, obs.segmentation))
        print("  ".join(line[:2]) + "  |  " + line[2])
    for name, tally in modes.items():
        print(f"{name}: {tally.summary()}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
