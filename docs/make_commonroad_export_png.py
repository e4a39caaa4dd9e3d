"""Draw one exported CommonRoad scenario with commonroad-io's own MPRenderer: docs/commonroad_export.png.

The window is a crossing twin on the built-in root (SYN_Roundabout, recording 000, frame0 130,
ego 11): exported with ``cobev export commonroad --twin``, read back with commonroad-io, drawn at
t = 0 (time step 29) with its lanelet network, every obstacle and the planning problem (initial
state and goal region), plus the 64 candidate solutions read back from their files: red where
the drivability checker says they collide (as cobev's label does), green where free; the ego's
box at t = 0 in black, the goal region (its recorded box at t = +1 s, grown) in yellow, every obstacle's box at t = 0 in blue with its path to t = +1 s.

Run from the repository root (needs the [commonroad] extra)::

    python docs/make_commonroad_export_png.py [--out docs/commonroad_export.png]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

SCENE, RECORDING, FRAME0, EGO = "SYN_Roundabout", "000", 130, "11"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/commonroad_export.png"))
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from commonroad.visualization.draw_params import MPDrawParams
    from commonroad.visualization.mp_renderer import MPRenderer
    from matplotlib.patches import Polygon

    from cobev.export.agreement import check_exported
    from cobev.export.commonroad import read_back, read_solution
    from cobev.geometry import box_corners

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "export"
        subprocess.run([sys.executable, "-m", "cobev.cli.main", "export", "commonroad",
                        "--scene", SCENE, "--recording", RECORDING, "--frame0", str(FRAME0),
                        "--ego", EGO, "--twin", "--out", str(out)], check=True)
        xml = next(out.glob("*.xml"))
        scenario, problems = read_back(xml)
        side = json.loads(xml.with_name(xml.name[:-4] + ".cobev.json").read_text())
        agreement = check_exported(xml)
        k0 = side["time_step_of_frame0"]
        pp = next(iter(problems.planning_problem_dict.values()))
        yaw0 = pp.initial_state.orientation
        x, y = pp.initial_state.position + 6.0 * np.array([np.cos(yaw0), np.sin(yaw0)])
        rnd = MPRenderer(figsize=(11, 7), plot_limits=[x - 20, x + 20, y - 12, y + 12])
        params = MPDrawParams()
        params.time_begin = k0
        params.dynamic_obstacle.show_label = False
        params.dynamic_obstacle.draw_icon = False
        params.dynamic_obstacle.trajectory.draw_trajectory = True
        params.dynamic_obstacle.time_end = k0 + 10
        params.lanelet_network.lanelet.show_label = False
        scenario.draw(rnd, draw_params=params)
        goal = params.planning_problem_set.planning_problem.goal_region.shape
        goal.opacity, goal.zorder = 0.35, 12
        problems.draw(rnd, draw_params=params.planning_problem_set)
        rnd.render()
        ax = rnd.ax
        corners = box_corners(np.asarray(pp.initial_state.position),
                              np.asarray(pp.initial_state.orientation),
                              np.asarray(side["ego"]["length_m"]), np.asarray(side["ego"]["width_m"]))
        ax.add_patch(Polygon(corners, closed=True, facecolor="#222222", edgecolor="black",
                             zorder=55, label="ego at t = 0"))
        for n, name in enumerate(side["candidates"]["files"]):
            traj = read_solution(out / name).planning_problem_solutions[0].trajectory
            pts = [s.position for s in traj.state_list]
            hit = bool(agreement.checker[n])  # free candidates drawn on top, thinner
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.6 if hit else 0.9,
                    zorder=60 if hit else 61, color="#d62728" if hit else "#2ca02c")
        kind = side["kind"]
        ax.set_title(f"{side['benchmark_id']} ({SCENE}/{RECORDING} frame0 {FRAME0}, ego {EGO}, "
                     f"{kind}) drawn by commonroad-io's MPRenderer at t = 0\n"
                     f"64 candidates: {int(agreement.checker.sum())} collide (red) by the "
                     f"drivability checker, {int(agreement.cobev.sum())} by cobev; "
                     f"{len(agreement.disagreements)} disagreements", fontsize=10)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        plt.savefig(args.out, dpi=110, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
