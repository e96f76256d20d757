"""Leader loss: kill the leader of a column mid-run, switch the survivors to a line, plot E(t).

Run it from the project folder: ``.venv/bin/python docs/examples/leader-loss.py [OUT.png]``.
Four robots start in a column (0 leads, then 1, 2, 3); at 10 s robot 0's process is killed
(SIGKILL); at 15 s robots 1, 2 and 3 are switched to a line led by robot 1; the run goes on
to 40 s. Lockstep, so the run is the same every time. The picture shows the team's formation
error E(t) against the formation commanded at each moment.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from matplotlib.figure import Figure

import formations

KILL_S, SWITCH_S, END_S = 10.0, 15.0, 40.0


def experiment(out: Path) -> formations.Result:
    scenario = formations.load(
        "fig9-diamond-column",
        duration_s=END_S,
        start_formation="column",
        phases=[{"at_s": 0, "formation": "column"}],
    )
    with formations.start(scenario, mode="lockstep", out=out) as run:
        run.wait_until(KILL_S)
        run.kill(0)  # the column's leader
        run.wait_until(SWITCH_S)
        run.switch("line", robots=[1, 2, 3])  # the survivors, robot 1 leading
    return run.result


def plot(result: formations.Result, path: Path) -> Path:
    figure = Figure(figsize=(8, 3.5), layout="constrained")
    ax = figure.subplots()
    ax.plot(result.t, result.error, color="k", lw=1.3, label="E(t) = max$_i$ e$_i$")
    ax.axvline(KILL_S, color="tab:red", ls=":", label="leader 0 killed")
    ax.axvline(SWITCH_S + 0.05, color="tab:blue", ls=":", label="survivors switched to a line")
    ax.set(xlabel="time t (s)", ylabel="formation error E (m)", title="Leader loss in a column of four")
    ax.set_xlim(0, END_S)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(loc="upper right", frameon=False)
    figure.savefig(path, dpi=110)
    return path


def main(argv: list[str]) -> int:
    picture = Path(argv[0]) if argv else Path("leader-loss.png")
    with tempfile.TemporaryDirectory() as tmp:
        result = experiment(Path(tmp) / "leader-loss.mcap")
        line = result.phases  # the scenario's phase (column), measured with the loss
        print(f"complete: {result.complete}, collisions: {result.collisions}, phases: {len(line)}")
        after = result.error[result.t > SWITCH_S + 10]
        print(f"E over the last {END_S - SWITCH_S - 10:.0f} s: max {after.max():.3f} m, final {result.error[-1]:.3f} m")
        print(plot(result, picture))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
