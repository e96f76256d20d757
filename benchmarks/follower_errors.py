"""Each follower's error in one atlas case, split along and across its leader's track.

Usage: .venv/bin/python benchmarks/follower_errors.py --family free --case 50 [--seed 1]
       [--last 40] [--set c14_lag_along_formation=false ...]

Runs the case (deploy/atlas.py ``make_case``) in-process with a recording in a temporary
folder and prints, per follower over the run's last ``--last`` seconds, the rms of its error
e_i (docs/measures.md: from its leader's position and low-passed heading phibar) along
and across that heading, the rms of e_i with the place laid from the team leader's
phibar instead, and the rms of its leader's phibar off the team leader's, all in D_i.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import formations
from agents.formations import CATALOGUE
from deploy.atlas import FAMILIES, RADIUS, make_case
from deploy.scenario import parse_scenario
from recording.metrics import desired_positions, reference_headings


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", choices=FAMILIES, default="free")
    parser.add_argument("--case", type=int, required=True)
    parser.add_argument("--seed", type=int, default=1, help="the atlas seed (default 1)")
    parser.add_argument("--last", type=float, default=40.0, help="the window at the run's end (s)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    case = make_case(args.family, args.case, args.seed)
    text = case.text
    if args.set:
        text += "[params]\n" + "".join(f"{name} = {value}\n" for name, value in (s.split("=", 1) for s in args.set))
    with tempfile.TemporaryDirectory() as folder:
        result = formations.run(parse_scenario(text), out=Path(folder) / "run.mcap", quiet=True)
        poses, t = result.poses, result.t
    dt = float(t[1] - t[0])
    phibar = reference_headings(poses[:, :, 2], dt)
    window = slice(len(t) - int(args.last / dt), len(t))
    shape = case.formation.split(" ")[0]
    print(f"# {case.name}: {case.formation}, {case.team} robots, d = {case.d} m; converged {result.converged}")
    print("robot,leader,along_rms_D,across_rms_D,error_rms_D,error_from_team_heading_rms_D,leader_heading_off_deg")
    for relation in CATALOGUE[shape](case.team, case.d, RADIUS):
        if relation.leader is None:
            continue
        i, j = relation.robot, relation.leader
        scale = relation.d + 2 * RADIUS
        # the place from the leader's phibar (the measure's), and from the team leader's
        team_heading = np.repeat(phibar[window, :1], poses.shape[1], axis=1)
        errors = [
            poses[window, i, :2] - desired_positions(poses[window], heading, relation, RADIUS, RADIUS)
            for heading in (phibar[window], team_heading)
        ]
        along = errors[0][:, 0] * np.cos(phibar[window, j]) + errors[0][:, 1] * np.sin(phibar[window, j])
        across = -errors[0][:, 0] * np.sin(phibar[window, j]) + errors[0][:, 1] * np.cos(phibar[window, j])
        off = np.degrees(np.angle(np.exp(1j * (phibar[window, j] - phibar[window, 0]))))
        print(
            f"{i},{j},{_rms(along) / scale:.3f},{_rms(across) / scale:.3f},"
            f"{_rms(np.hypot(*errors[0].T)) / scale:.3f},{_rms(np.hypot(*errors[1].T)) / scale:.3f},{_rms(off):.1f}"
        )


if __name__ == "__main__":
    main()
