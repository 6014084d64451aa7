"""The six inner x outer combinations on the three paths (paper profile, no
link, firmware defaults): the figures of docs/firmware.md's table.

    PYTHONPATH=. python tools/tuning/combinations.py
"""
from __future__ import annotations

from hil_sim.runner import run_sil

COMBOS = ("P-D", "P-B", "S-D", "S-B", "2S-D", "2S-B")
TRAJS = {"circle": 30.0, "trifolium": 62.8, "hexagon": 48.0}


def fmt(v, nd=3):
    return "—" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def main():
    print("| ctrl | path | diverged | tilt settling (release) | tilt ±1.5° | e_x settling | CFI | "
          "peak τ_v, τ_ω (N·m) | max |θ| after settling |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in COMBOS:
        for traj, T in TRAJS.items():
            s = run_sil(traj, ctrl=c, profile="paper", link="none", duration_s=T).summary
            div = (f"yes ({s['diverged_reason']} at {s['diverged_at_s']:.2f} s)" if s["diverged"]
                   else "no")
            print(f"| {c} | {traj} | {div} | {fmt(s.get('tilt_settling_s'), 2)} "
                  f"({fmt(s.get('tilt_settling_release_s'), 2)}) | {fmt(s.get('tilt_settling_1p5deg_s'), 2)} | "
                  f"{fmt(s.get('ex_settling_s'), 2)} | {fmt(s.get('cfi'), 4)} | "
                  f"{fmt(s.get('peak_tau_v_nm'), 2)}, {fmt(s.get('peak_tau_w_nm'), 3)} | "
                  f"{fmt(s.get('max_abs_tilt_after_settling_rad'), 4)} |", flush=True)


if __name__ == "__main__":
    main()
