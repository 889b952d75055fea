#!/usr/bin/env python3
"""Figures of an excaplan_sim run, like the paper's Fig. 6-8.

usage: plot_sim.py DIR [--machine FILE]

Reads DIR/log.csv, DIR/terrain.csv and DIR/summary.json and writes
  DIR/tip_path.png      tip path with terrain, target and the global reference (Fig. 6)
  DIR/tracking.png      cylinder lengths: local plan, global reference, measured (Fig. 7a/8a)
  DIR/limits.png        normalized inputs, power and pump flows against their limits (Fig. 7b-c)
  DIR/disturbance.png   estimated against modeled disturbance (Fig. 7d/8d)
  DIR/terrain.png       the surface after each pass, the target and the achievable goal
  DIR/terrain.gif       the passes one by one (with Pillow, when there are more than two)
"""
import csv
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    cols = {k: [] for k in rows[0].keys()} if rows else {}
    for r in rows:
        for k, v in r.items():
            cols[k].append(float(v))
    return cols


def load_limits(machine_path):
    with open(machine_path) as f:
        m = json.load(f)
    return m["limits"]


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    out = sys.argv[1]
    here = os.path.dirname(os.path.abspath(__file__))
    machine = os.path.join(here, "..", "data", "hx300l_class.json")
    if "--machine" in sys.argv:
        machine = sys.argv[sys.argv.index("--machine") + 1]
    lim = load_limits(machine)
    log = read_csv(os.path.join(out, "log.csv"))
    terrain = read_csv(os.path.join(out, "terrain.csv"))
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    t = log["t"]
    title = os.path.basename(summary.get("scenario", out)).replace(".json", "")

    # Tip path in the dig plane (F_C x, z), digging samples only (swing near the dig swing).
    fig, ax = plt.subplots(figsize=(9, 4.5))
    passes = sorted(set(int(p) for p in terrain["pass"]))
    for p in passes:
        xs = [x for x, q in zip(terrain["x"], terrain["pass"]) if int(q) == p]
        zs = [z for z, q in zip(terrain["z_surface"], terrain["pass"]) if int(q) == p]
        ax.plot(xs, zs, color="saddlebrown" if p == 0 else "peru", lw=1.5 if p == 0 else 1.0,
                label="surface" if p == 0 else ("surface after passes" if p == passes[1] else None))
    xs0 = [x for x, q in zip(terrain["x"], terrain["pass"]) if int(q) == 0]
    zt0 = [z for z, q in zip(terrain["z_target"], terrain["pass"]) if int(q) == 0]
    ax.plot(xs0, zt0, "k--", lw=1, label="target")
    r = [((x * x + y * y) ** 0.5, z) for x, y, z in zip(log["tip_x"], log["tip_y"], log["tip_z"])]
    rg = [((x * x + y * y) ** 0.5, z) for x, y, z in zip(log["ref_tip_x"], log["ref_tip_y"], log["ref_tip_z"])]
    ax.plot([a for a, _ in rg], [b for _, b in rg], "r--", lw=1, label="global reference")
    ax.plot([a for a, _ in r], [b for _, b in r], "b", lw=1.2, label="tip (closed loop)")
    ax.set_xlabel("radial distance from the swing axis [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    ax.set_xlim(0, 11)
    ax.set_title(f"{title}: tip path")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "tip_path.png"), dpi=120)
    plt.close(fig)

    # Tracking of cylinder lengths.
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    names = [("psi", "swing ψ [rad]"), ("L_B", "boom L_B [m]"), ("L_A", "arm L_A [m]"), ("L_K", "bucket L_K [m]")]
    for ax, (n, label) in zip(axes.flat, names):
        meas = log["psi_L"] if n == "psi" else log[n]
        ax.plot(t, log["ref_" + n], "r--", lw=1, label="GP")
        ax.plot(t, log["loc_" + n], "g", lw=1, label="LP")
        ax.plot(t, meas, "b", lw=0.8, label="measured")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: global reference (GP), local plan (LP) and measured")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "tracking.png"), dpi=120)
    plt.close(fig)

    # Normalized inputs, power and flows.
    fig, axes = plt.subplots(3, 2, figsize=(10, 7.5), sharex=True)
    for ax, j, n in zip(axes.flat[:4], range(4), ["u_U", "u_B", "u_A", "u_K"]):
        scale = max(abs(lim["force_min"][j]), lim["force_max"][j])
        ax.plot(t, [v / scale for v in log[n]], "b", lw=0.8)
        ax.axhline(lim["force_max"][j] / scale, color="r", ls="--", lw=1)
        ax.axhline(lim["force_min"][j] / scale, color="r", ls="--", lw=1)
        ax.set_ylabel(n + " / ū")
        ax.grid(alpha=0.3)
    axes[2, 0].plot(t, [p / lim["power_max"] for p in log["power"]], "b", lw=0.8)
    axes[2, 0].axhline(1.0, color="r", ls="--", lw=1)
    axes[2, 0].set_ylabel("power / p̄")
    for i, c in enumerate(["b", "g"]):
        axes[2, 1].plot(t, [f / lim["pump_flow_max"][i] for f in log[f"flow_{i + 1}"]], c, lw=0.8,
                        label=f"pump {i + 1}")
    axes[2, 1].axhline(1.0, color="r", ls="--", lw=1)
    axes[2, 1].set_ylabel("flow / f̄")
    axes[2, 1].legend(fontsize=8)
    for ax in axes[2]:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: applied inputs, power and pump flows (normalized by their limits)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "limits.png"), dpi=120)
    plt.close(fig)

    # Disturbance estimate.
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for ax, n, label in zip(axes.flat, ["U", "B", "A", "K"], ["swing [N m]", "boom [N m]", "arm [N m]", "bucket [N m]"]):
        ax.plot(t, log["d_" + n], "r", lw=1, label="modeled Δ")
        ax.plot(t, log["dh_" + n], "k", lw=0.8, label="estimate Δ̂")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: joint-space disturbance and its momentum-observer estimate")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "disturbance.png"), dpi=120)
    plt.close(fig)

    # Terrain after each pass, against the target and the achievable goal.
    goal0 = [z for z, q in zip(terrain.get("z_goal", terrain["z_target"]), terrain["pass"]) if int(q) == 0]

    def profile(p):
        xs = [x for x, q in zip(terrain["x"], terrain["pass"]) if int(q) == p]
        zs = [z for z, q in zip(terrain["z_surface"], terrain["pass"]) if int(q) == p]
        return xs, zs

    def frame(ax, upto):
        for p in passes:
            if p > upto:
                break
            xs, zs = profile(p)
            last = p == upto
            ax.plot(xs, zs, lw=1.8 if last or p == 0 else 0.8, color=None if last or p == 0 else "0.7",
                    label="initial" if p == 0 else (f"after pass {p}" if last else None))
        ax.plot(xs0, zt0, "k--", lw=1, label="target")
        ax.plot(xs0, goal0, "r:", lw=1.2, label="achievable goal")
        ax.set_xlim(3, 11)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")
        ax.set_title(f"{title}: terrain after {upto} pass{'es' if upto != 1 else ''}")
        ax.legend(fontsize=8, loc="lower left")
        ax.grid(alpha=0.3)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    frame(ax, passes[-1])
    fig.tight_layout()
    fig.savefig(os.path.join(out, "terrain.png"), dpi=120)
    plt.close(fig)

    # The passes as an animated GIF (Pillow), when there are several.
    if len(passes) > 2:
        try:
            from matplotlib.animation import FuncAnimation, PillowWriter
        except ImportError:
            print("plot_sim.py: no Pillow, terrain.gif skipped", file=sys.stderr)
        else:
            fig, ax = plt.subplots(figsize=(9, 3.5))
            lo = min(min(zt0), min(terrain["z_surface"])) - 0.2
            hi = max(terrain["z_surface"]) + 0.3

            def draw(i):
                ax.clear()
                frame(ax, passes[i])
                ax.set_ylim(lo, hi)

            anim = FuncAnimation(fig, draw, frames=len(passes))
            anim.save(os.path.join(out, "terrain.gif"), writer=PillowWriter(fps=2), dpi=80)
            plt.close(fig)
    return 0


if __name__ == "__main__":
    sys.exit(main())
