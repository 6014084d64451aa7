"""Benchmark: cost of the Bluetooth link mock over a 48 s run at 200 Hz.

The runner's pattern: the vehicle reads and writes every 5 ms tick with
~10 KB/s of telemetry; the ground polls at 50 Hz with a 1 Hz heartbeat.
Prints the best of 3 wall times per link kind, beside an empty loop measured
in the same run (budget: well under 0.1 s per 48 s run).

    python tools/bench/btlink_cost.py
"""
import time

from hil_sim.btlink import make_link


def run(kind, preset=None, empty=False):
    frame, hb = bytes(range(50)), bytes(21)
    link = make_link(kind, seed=1, preset=preset)
    v, g = link.vehicle, link.ground
    t0 = time.perf_counter()
    for k in range(48 * 200):
        t = k * 0.005
        if empty:
            continue
        v.read(t)
        v.write(frame, t)
        if k % 4 == 0:
            g.read(t)
            if k % 200 == 0:
                g.write(hb, t)
    dt = time.perf_counter() - t0
    return dt, link.stats()["vehicle_to_ground"]["dropped"]["overflow"]


def main():
    base = min(run("ideal", empty=True)[0] for _ in range(3))
    print(f"empty loop                 {base * 1e3:7.1f} ms")
    for kind, preset in (("ideal", None), ("spp", None), ("ble", "nus-mtu247-15ms")):
        best = min(run(kind, preset) for _ in range(3))
        print(f"{kind:5s} {preset or 'default':20s} {best[0] * 1e3:7.1f} ms  "
              f"({best[0] / base:5.1f}x the empty loop; overflow drops {best[1]})")


if __name__ == "__main__":
    main()
