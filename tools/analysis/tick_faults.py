"""The firmware's reaction to each tick fault of issue 16 ("Time"), measured
(docs/firmware.md, "Time: the tick policy"): realistic circle, SPP link, the
scripted ground station, seeds 0..N-1; per case the reaction and its delay,
fell_while_armed, falls, the largest |theta| after the onset, the distance
driven from the reaction to the standstill and the RMS position error before
the onset against the clean run.

    python tools/analysis/tick_faults.py [--seeds N]
"""
import argparse

import numpy as np

from hil_sim.runner import run_sil

CASES = ["", "tick-stall@5+0.1", "tick-stall@5+1", "tick-jump@5:-100", "tick-jump@5:2000",
         "tick-jump@5:1000000000"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--start-tick", type=int, default=0)
    a = ap.parse_args()
    print("| case | reaction (after the onset) | falls | fell while armed | max abs theta after | "
          "stop distance | final speed | steady RMS pos error (t >= 10 s) |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in CASES:
        rows = []
        for seed in range(a.seeds):
            r = run_sil(traj="circle", profile="realistic", link="spp", seed=seed,
                        duration_s=15.0, faults=(spec,) if spec else (),
                        start_tick=a.start_tick)
            s, log = r.summary, r.log
            t = log["t_s"]
            re = (s["fault_reactions"] or [{}])[0]
            tr = re.get("t_reaction_s")
            after = t >= (5.0 if spec else 0.0)
            dist = np.nan
            if tr is not None:
                k = t >= tr
                dist = float(np.sum(np.hypot(np.diff(log["x_m"][k]), np.diff(log["y_m"][k]))))
            rows.append((re.get("reaction", "-"), re.get("after_s"), s["diverged"],
                         s["fell_while_armed"], float(np.max(np.abs(log["theta_rad"][after]))),
                         dist, abs(float(log["v_mps"][-1])), s.get("steady_rms_pos_m")))
        reacts = sorted(set(r[0] for r in rows))
        afters = [r[1] for r in rows if r[1] is not None]
        aft = f" ({min(afters):.3f} .. {max(afters):.3f} s)" if afters else ""
        d = [r[5] for r in rows if np.isfinite(r[5])]
        rms = [r[7] for r in rows if r[7] is not None]
        print(f"| {spec or 'clean'} | {', '.join(reacts)}{aft} | {sum(r[2] for r in rows)} of "
              f"{len(rows)} | {sum(bool(r[3]) for r in rows)} | "
              f"{max(r[4] for r in rows):.3f} rad | "
              f"{(f'{max(d):.2f} m' if d else '-')} | {max(r[6] for r in rows):.3f} m/s | "
              f"{(f'{np.mean(rms):.4f} m' if rms else '-')} |")


if __name__ == "__main__":
    main()
