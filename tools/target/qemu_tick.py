#!/usr/bin/env python3
"""The control tick on QEMU's STM32F405 (qemu-system-arm -M netduinoplus2).

Runs firmware_qemu.elf (tools/target/tickbench.c built for the Cortex-M4F with
-DTWIP_TICKBENCH_QEMU: the same scenarios as the host callgrind driver, on
the same firmware objects as firmware.elf) with -icount, so that virtual time
advances by a fixed amount per executed guest instruction. The image times
each twip_step() with the SysTick counter and reports over semihosting; a
calibration loop of exactly 20,000 instructions converts SysTick counts into
instructions. The figures are therefore Cortex-M4 (Thumb-2) instructions per
tick, deterministic; they are not cycles: QEMU models neither the pipeline,
the flash wait states nor the FPU latencies (DWT CYCCNT is not modelled).

Exit status: 0 with the figures; 2 when QEMU or the image is missing (the
report says "not run" and why); 1 when the run failed.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

SCENARIOS = ("typical", "uwb1", "uwb4", "mavlink", "combined", "worst",
             "keyed_combined", "keyed_worst")  # keyed: the worst tick of each keyed sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))
import targetcheck as tc  # noqa: E402


def parse(out: str) -> dict:
    counts = {m.group(1): int(m.group(2)) for m in re.finditer(r"^qemu (\w+) systick (\d+)$", out, re.M)}
    if "calib20000" not in counts or counts["calib20000"] <= 0:
        raise ValueError("no calibration figure in the QEMU output")
    counts.update({k: v for k, v in tc.keyed_families(counts).items() if k != "keyed_seq"})
    per_instr = counts["calib20000"] / 20000.0
    return {k: round(counts[k] / per_instr) for k in SCENARIOS if k in counts}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build-dir", type=Path, required=True)
    ap.add_argument("--qemu", default="qemu-system-arm")
    a = ap.parse_args(argv)
    elf = a.build_dir / "firmware" / "target" / "firmware_qemu.elf"
    if shutil.which(a.qemu) is None:
        print(f"not run: {a.qemu} not installed (apt-get install -y qemu-system-arm)")
        return 2
    if not elf.exists():
        print(f"not run: {elf} was not built (TWIP_LINK=OFF?)")
        return 2
    cmd = [a.qemu, "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-serial", "null",
           "-semihosting-config", "enable=on,target=native", "-icount", "shift=3", "-kernel", str(elf)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        print("FAILED: QEMU did not finish within 120 s")
        return 1
    out = p.stdout + p.stderr
    if p.returncode != 0 or "qemu done" not in out:
        print(f"FAILED (exit {p.returncode}):\n{out}")
        return 1
    figs = parse(out)
    print("machine netduinoplus2 (STM32F405, Cortex-M4F), -icount shift=3; Thumb-2 instructions per twip_step():")
    for k in SCENARIOS:
        print(f"  {k:<14} {figs.get(k, '?'):>8} instructions")
    bad = [line for line in out.splitlines() if "UNEXPECTED" in line]
    if bad or set(figs) != set(SCENARIOS):
        print("FAILED: " + "; ".join(bad or ["missing scenarios"]))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
