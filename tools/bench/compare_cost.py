"""Benchmark: wall time of the 18-run comparison (`pytwip compare`).

Until all six controllers exist in the firmware only 2S-B runs, so this runs
2S-B six times on each of the three trajectories (18 full-length runs of the
paper profile, the same work as the real comparison) through
pytwip.compare.run_compare, once per link kind asked for, and prints the
total wall time, the CPU seconds the workers used (what the wall time would
be on idle cores: CPU / jobs) and the runs' simulated / wall seconds. The machine may be
shared: the load average is printed beside the figures.

    python tools/bench/compare_cost.py [--jobs N] [--links spp,none] [--copies 6]
"""
import argparse
import os
import statistics

from pytwip import compare as cmp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=os.cpu_count())
    ap.add_argument("--links", default="spp,none")
    ap.add_argument("--copies", type=int, default=6, help="2S-B runs per trajectory")
    ap.add_argument("--ctrl", default="2S-B")
    a = ap.parse_args()
    print(f"cores {os.cpu_count()}, jobs {a.jobs}, load average before "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for link in a.links.split(","):
        cfg = cmp.CompareConfig(ctrls=(a.ctrl,) * a.copies, link=link, jobs=a.jobs)
        t0 = os.times()
        res = cmp.run_compare(cfg)
        t1 = os.times()
        cpu = (t1.children_user + t1.children_system + t1.user + t1.system
               - t0.children_user - t0.children_system - t0.user - t0.system)
        ran = [r for r in res.runs if not r.error]
        ratios = [r.summary["simulated_s"] / r.wall_s for r in ran]
        sim = sum(r.summary["simulated_s"] for r in ran)
        print(f"link {link}: {len(res.runs)} runs ({len(ran)} ran) in {res.wall_s:.1f} s wall; "
              f"{sim:.0f} simulated s; per run simulated/wall: median {statistics.median(ratios):.1f}, "
              f"min {min(ratios):.1f}, max {max(ratios):.1f}; load average after "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"  CPU time of the workers {cpu:.1f} s: on {a.jobs} idle cores about "
              f"{cpu / a.jobs:.1f} s wall")
        for traj in cmp.DEFAULT_TRAJS:
            w = [r.wall_s for r in ran if r.traj == traj]
            if w:
                print(f"  {traj:<10} {len(w)} runs, wall per run median {statistics.median(w):.2f} s")


if __name__ == "__main__":
    main()
