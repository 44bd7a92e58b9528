"""How far contact leaves the arm from a segment's first sample when the segment starts.

The simulator refuses a segment that starts more than `START_TOLERANCE_RAD` away from the
measured joints (no silent blending); this prints, over RANDOM episodes on one scene, the
largest offset of every execution, by pick segment list, and the largest overall.
Every service runs in this process (`services.planner.local_cell`).

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.segment_offsets [--seeds 3] [--scene demo]
"""

from __future__ import annotations

import argparse

from protocol import messages as m
from services.planner.local_cell import LocalCell
from services.sim import simulator
from services.sim.simulator import START_TOLERANCE_RAD, Simulator


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="episodes, seeds 0..N-1 (3)")
    parser.add_argument("--scene", default="demo", help="scene name (demo)")
    args = parser.parse_args(argv)
    offsets: list[tuple[int, float, str]] = []  # (segments, offset [rad], reason)
    run = Simulator.execute

    def recording(self: Simulator, segments, deadline=float("inf")):  # its own, measured
        out = run(self, segments, deadline)
        offsets.append((len(segments), out.start_offset_max_rad, out.reason))
        return out

    simulator.Simulator.execute = recording  # type: ignore[method-assign]
    cell = LocalCell()
    executive = cell.executive()
    for seed in range(args.seeds):
        first = len(offsets)
        request = m.EpisodeRequest(
            scene=args.scene, policy="random", seed=seed, max_picks=10, episode_id=f"o{seed}"
        )
        result = executive.run(request)
        picks = [o for o in offsets[first:] if o[0] > 1]
        worst = max((o[1] for o in picks), default=0.0)
        print(
            f"seed {seed}: {result.reason}, {result.picks} picks; largest offset at a segment "
            f"start over {len(picks)} pick executions: {1e3 * worst:.2f} mrad"
        )
        for _, _, reason in offsets[first:]:
            if "off the segment's start" in reason:
                print(f"  stopped: {reason}")
    worst = max((o[1] for o in offsets), default=0.0)
    print(f"largest offset over {len(offsets)} executions: {1e3 * worst:.2f} mrad "
          f"(tolerance {1e3 * START_TOLERANCE_RAD:.0f} mrad)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
