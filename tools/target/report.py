#!/usr/bin/env python3
"""Report of the Cortex-M4F target image: every figure next to its budget, and
the checks. Exit status 1 when a check fails (the preset build then fails).

Run by the twip_target_report target of the cortex-m4f presets
(`cmake --build --preset cortex-m4f`), or by hand:

  python tools/target/report.py --build-dir build/cortex-m4f \
      --elf build/cortex-m4f/firmware/target/firmware.elf \
      --map build/cortex-m4f/firmware/target/firmware.map

Figures: flash and static RAM of the image and per module (from the GNU ld
map), the worst-case stack of the control tick (GCC -fstack-usage .su files
on the call graph from the image's disassembly; -fcallgraph-info=su .ci files
for the indirect calls), the host instructions of one control tick under
valgrind's callgrind (tools/target/tickbench.c), and the tick under QEMU's
netduinoplus2 (STM32F405) when qemu-system-arm is installed. docs/target.md.
"""
from __future__ import annotations

import argparse
import json
import re
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import targetcheck as tc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

# Bytes the Cortex-M4F stacks on exception entry with the FPU enabled
# (extended frame: R0-R3, R12, LR, PC, xPSR + S0-S15, FPSCR, reserved = 26
# words; ARMv7-M ARM B1.5.7), plus 4 for the alignment pad.
EXC_ENTRY_BYTES = 26 * 4 + 4

# Indirect calls on the tick's call graph that are known and bounded:
ALLOWED_INDIRECT = {
    # mavlink_helpers.h mavlink_frame_char_buffer(): status->signing->
    # accept_unsigned_callback(), only called when status->signing != NULL.
    # link.c never gives the generated parser a signing struct (it checks
    # signatures itself, time-sliced: docs/security.md), so the call is never made.
    "twip_link_poll": "MAVLink accept_unsigned_callback (status->signing is NULL: never called)",
}


def run(cmd, **kw) -> str:
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw).stdout


class Report:
    def __init__(self, advisory=()):
        self.failures: list[str] = []
        self.advisories: list[str] = []
        self.figures: dict = {}
        self.advisory = set(advisory)

    def line(self, name: str, value, budget=None, unit: str = "", ok=None):
        if budget is None:
            print(f"  {name:<44} {value:>10} {unit}")
            return
        ok = (value <= budget) if ok is None else ok
        advisory = any(name.startswith(k) for k in self.advisory)
        verdict = "OK" if ok else ("OVER BUDGET (advisory in this build: --advisory)" if advisory else "OVER BUDGET")
        print(f"  {name:<44} {value:>10} {unit:<6} budget {budget:>8} {unit:<6} {verdict}")
        if not ok:
            (self.advisories if advisory else self.failures).append(f"{name}: {value} {unit} > {budget} {unit}")


def section(title: str):
    print(f"\n--- {title} " + "-" * max(0, 70 - len(title)))


def object_files(build_dir: Path) -> list[Path]:
    objs = sorted(build_dir.glob("firmware/CMakeFiles/twip.dir/src/*.obj"))
    objs += sorted(build_dir.glob("firmware/target/CMakeFiles/firmware.elf.dir/*.obj"))
    return objs


def memory(rep: Report, a, budgets) -> None:
    section("memory (STM32F405RG: 1 MiB flash, 128 KiB main SRAM used)")
    secs = tc.sections_from_objdump_h(run([a.objdump, "-h", str(a.elf)]))
    use = tc.image_usage(secs)
    rep.figures["memory"] = use
    rep.line("flash (.isr_vector + .text + .rodata + .data init)", use["flash"], budgets["flash"], "B")
    rep.line("static RAM (.data + .bss)", use["ram"], budgets["ram"], "B")
    rep.line("reserved main stack (.stack, not in static RAM)", use["stack_reserved"], unit="B")

    mods = tc.module_sizes(tc.read(a.map))
    grouped = tc.group_modules(mods)
    rep.figures["modules"] = grouped
    print("\n  per module (map file)            text  rodata    data     bss   flash     RAM")
    rows = sorted(grouped.items(), key=lambda kv: -(kv[1]["text"] + kv[1]["rodata"] + kv[1]["data"]))
    for name, d in rows:
        flash = d["text"] + d["rodata"] + d["data"]
        ram = d["data"] + d["bss"]
        print(f"  {name:<30} {d['text']:>7} {d['rodata']:>7} {d['data']:>7} {d['bss']:>7} {flash:>7} {ram:>7}")
    top_ram = sorted(grouped.items(), key=lambda kv: -(kv[1]["data"] + kv[1]["bss"]))[:5]
    print("  top 5 RAM: " + ", ".join(f"{n} {d['data'] + d['bss']} B" for n, d in top_ram))
    fw_sizes(rep, a)
    libm = sorted(n for n in mods if n.startswith("libm.a("))
    print("  newlib libm members linked: " + ", ".join(m[7:-1] for m in libm))


FW_MEMBERS = ("link", "cfg", "scratch_cfg", "scratch", "est", "ctrl", "uwb", "odo", "cal", "att", "traj",
              "imu", "boot", "state", "ref", "ctrl_out", "uwb_fix", "imu_sample")


def fw_sizes(rep: Report, a) -> None:
    """The firmware's state is one twip_fw_t (main.c's s_fw): its members'
    sizes on the target, compiled with the cross compiler and read back with nm -S."""
    if not a.cc:
        return
    with tempfile.TemporaryDirectory() as td:
        src = Path(td) / "sz.c"
        lines = ['#include "twip/twip.h"', "#define SZ(m) const unsigned char twip_sz_##m[sizeof(((twip_fw_t *)0)->m)] = {1};"]
        lines += [f"SZ({m})" for m in FW_MEMBERS]
        lines.append("const unsigned char twip_sz_total[sizeof(twip_fw_t)] = {1};")
        src.write_text("\n".join(lines) + "\n")
        obj = Path(td) / "sz.o"
        run([a.cc, "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-c",
             f"-I{ROOT / 'firmware' / 'include'}", str(src), "-o", str(obj)])
        sizes = {}
        for line in run([a.nm, "-S", str(obj)]).splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[3].startswith("twip_sz_"):
                sizes[parts[3][8:]] = int(parts[1], 16)
    total = sizes.pop("total", 0)
    rep.figures["fw_object"] = {"total": total, **sizes}
    rest = total - sum(sizes.values())
    top = sorted(sizes.items(), key=lambda kv: -kv[1])
    print(f"\n  twip_fw_t (main.c s_fw) = {total} B on the target; by member (module):")
    print("    " + ", ".join(f"{k} {v}" for k, v in top) + f", other fields/padding {rest}")


def doubles_and_heap(rep: Report, a) -> None:
    section("double precision and heap")
    found = []
    for obj in object_files(a.build_dir):
        for hit in tc.double_ops_in_objdump(run([a.objdump, "-d", str(obj)])):
            found.append(f"{obj.name}: {hit}")
        for hit in tc.double_symbols_in_nm(run([a.nm, str(obj)])):
            found.append(f"{obj.name}: {hit}")
    image = [f"firmware.elf: {h}" for h in tc.double_ops_in_objdump(run([a.objdump, "-d", str(a.elf)]))]
    image += [f"firmware.elf: {h}" for h in tc.double_symbols_in_nm(run([a.nm, str(a.elf)]))]
    found += image
    rep.figures["double_ops"] = found
    print(f"  checked: {len(object_files(a.build_dir))} firmware objects and the linked image "
          "(our code and every newlib/libgcc member it pulls in)")
    rep.line("double-precision operations / helpers", len(found), 0, "")
    for f in found[:40]:
        print("    " + f)
    heap = tc.heap_symbols_in_nm(run([a.nm, str(a.elf)]))
    rep.figures["heap_symbols"] = heap
    rep.line("heap symbols (malloc, free, _sbrk, _malloc_r, ...)", len(heap), 0, "")
    for h in heap:
        print("    " + h)
    probs = tc.vector_problems(run([a.nm, str(a.elf)]))
    rep.failures += probs
    print("  vector table: " + ("twip_vector_table at the flash origin; Reset/SysTick/USART2/USART3 handlers are "
                                "the image's own (not Default_Handler)" if not probs else "; ".join(probs)))


def stack(rep: Report, a, budgets) -> None:
    section("stack (-fstack-usage frames on the call graph of the image)")
    dis = run([a.objdump, "-d", str(a.elf)])
    funcs = tc.parse_objdump_functions(dis)
    su = []
    obj_dirs = [a.build_dir / "firmware/CMakeFiles/twip.dir", a.build_dir / "firmware/target/CMakeFiles/firmware.elf.dir"]
    for p in sorted(q for d in obj_dirs for q in d.rglob("*.su")):
        su += tc.parse_su(tc.read(p))
    tc.apply_su(funcs, su)
    ci_indirect = set()
    for p in sorted(q for d in obj_dirs for q in d.rglob("*.ci")):
        ci_indirect.update(tc.parse_ci_indirect(tc.read(p)))
    biggest = max(funcs.values(), key=lambda f: f.frame or 0)
    rep.line(f"largest frame ({biggest.name})", biggest.frame or 0, budgets["frame"], "B")
    dyn = sorted(f.name for f in funcs.values() if f.frame_src == "su-dynamic")
    if dyn:
        rep.failures.append(f"dynamic stack frames (alloca/VLA): {dyn}")
    est = sorted(f.name for f in funcs.values() if f.frame_src == "prologue" and (f.frame or 0) > 0)
    print(f"  frames: {sum(1 for f in funcs.values() if f.frame_src == 'su')} from .su files, "
          f"{len(est)} toolchain functions from their prologue (push/vpush/sub sp)")
    results = {}
    for root, entry, budget in (("twip_step", 0, None), ("SysTick_Handler", EXC_ENTRY_BYTES, budgets["tick_stack"]),
                                ("USART2_IRQHandler", EXC_ENTRY_BYTES, None), ("main", 0, None)):
        r = tc.worst_stack(funcs, root, ALLOWED_INDIRECT, entry)
        results[root] = r
        label = f"worst stack from {root}" + (" (+ FPU exception frame)" if entry else "")
        if budget is None:
            rep.line(label, r.depth, unit="B")
        else:
            rep.line(label, r.depth, budget, "B")
        print("      path: " + " > ".join(r.path))
        if root in ("twip_step", "SysTick_Handler"):
            if r.recursion:
                rep.failures.append(f"recursion on the tick: {r.recursion}")
            if r.indirect:
                rep.failures.append(f"unbounded indirect calls on the tick: {r.indirect}")
            if r.unknown:
                rep.failures.append(f"functions without disassembly on the tick: {r.unknown}")
    # SysTick and USART2/3 share one priority: at most one ISR on top of main
    isr = max(results["SysTick_Handler"].depth, results["USART2_IRQHandler"].depth)
    total = results["main"].depth + isr
    use = tc.image_usage(tc.sections_from_objdump_h(run([a.objdump, "-h", str(a.elf)])))
    rep.line("main (boot path) + deepest ISR vs reserved stack", total, use["stack_reserved"], "B")
    print(f"  recursion on the tick: {results['SysTick_Handler'].recursion or 'none'}")
    print("  indirect calls (.ci): " + (", ".join(sorted(ci_indirect)) or "none"))
    for fn, why in ALLOWED_INDIRECT.items():
        print(f"    {fn}: {why}")
    print("    (twip_mpu_boot_run, board.c rd/wr: the I2C callbacks, boot only -- not on the tick)")
    rep.figures["stack"] = {k: {"depth": v.depth, "path": v.path} for k, v in results.items()}
    rep.figures["stack"]["largest_frame"] = {"name": biggest.name, "bytes": biggest.frame}


def callgrind(rep: Report, a, budgets) -> None:
    section("host instructions per control tick (valgrind callgrind, -O2)")
    if shutil.which("valgrind") is None:
        msg = "valgrind not installed (apt-get install -y valgrind)"
        if a.no_callgrind:
            print("  SKIPPED: " + msg)
            return
        rep.failures.append(msg)
        print("  FAILED: " + msg)
        return
    if a.no_callgrind:
        print("  SKIPPED (--no-callgrind)")
        return
    hb = a.build_dir / "host-tickbench"
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "CFLAGS", "LDFLAGS")}
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    run(["cmake", "-S", str(ROOT / "firmware"), "-B", str(hb), *gen, "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
         "-DTWIP_TICKBENCH=ON", "-DTWIP_LINK=ON", "-DTWIP_TESTS=OFF", f"-DPython3_EXECUTABLE={a.python}"], env=env)
    run(["cmake", "--build", str(hb)], env=env)
    counts = tickbench_counts(hb / "twip_tickbench")
    rep.figures["instructions"] = counts
    names = {"typical": "typical tick (no UWB, no link, no telemetry)",
             "uwb1": "tick with one UWB range",
             "uwb4": "tick with four UWB ranges (LS fix + 4 EKF updates)",
             "mavlink": "tick parsing a PARAM_SET frame + telemetry",
             "combined": "PARAM_SET frame + telemetry + four ranges"}
    rep.line(names["typical"], counts["typical"], budgets["typical_instr"], "instr")
    for k in ("uwb1", "uwb4", "mavlink", "combined"):
        rep.line(names[k], counts[k], budgets["worst_instr"], "instr")
    rep.line("flood: LINK_RX_BUDGET of PARAM_SETs (LINK_RX_FRAMES acted on) + 4 ranges",
             counts["worst"], budgets["worst_instr"], "instr")
    # With a signing key installed every frame in and out is hashed (SHA-256),
    # time-sliced at LINK_SIG_BLOCKS compressions per tick: each keyed figure
    # is the most costly tick of a whole sequence, from the frames' arrival to
    # the last signature, every tick with four new ranges (docs/target.md).
    for k, label in (("keyed_combined", "keyed: one signed PARAM_SET, worst tick of its sequence"),
                     ("keyed_worst", "keyed: the signed flood, worst tick of its sequence")):
        rep.line(label, counts[k], budgets["worst_instr"], "instr")
        seq = counts["keyed_seq"][k]
        print(f"      ({seq['ticks']} ticks measured over {seq['runs']} arrival offsets; the worst is {seq['argmax']})")
    worst = max(counts[k] for k in ("typical", "uwb1", "uwb4", "mavlink", "combined", "worst",
                                    "keyed_combined", "keyed_worst"))
    rep.line("worst of these ticks", worst, budgets["worst_instr"], "instr")
    print("  driver (tools/target/tickbench.c), per measured tick:")
    for line in counts["driver_log"]:
        print("    " + line)


def tickbench_counts(exe: Path) -> dict:
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "cg.out"
        p = subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no",
                            f"--callgrind-out-file={out}", str(exe)], capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"tickbench failed under valgrind:\n{p.stdout}\n{p.stderr}")
        counts: dict = {}
        for f in sorted(Path(td).glob("cg.out.*")):
            text = f.read_text()
            trig = tc.callgrind_trigger(text)
            if trig.startswith("Client Request:"):
                counts[trig.split(":", 1)[1].strip()] = tc.callgrind_total(text)
        counts.update(tc.keyed_families(counts))
        missing = {"typical", "uwb1", "uwb4", "mavlink", "combined", "worst",
                   "keyed_combined", "keyed_worst"} - set(counts)
        if missing:
            raise SystemExit(f"tickbench: no callgrind dump for {sorted(missing)}")
        counts["driver_log"] = p.stdout.strip().splitlines()
        return counts


QEMU_NAMES = {"typical": "typical tick", "uwb1": "one UWB range", "uwb4": "four UWB ranges",
              "mavlink": "PARAM_SET + telemetry", "combined": "PARAM_SET + telemetry + four ranges",
              "worst": "flood + four ranges", "keyed_combined": "keyed: one signed PARAM_SET",
              "keyed_worst": "keyed: the signed flood"}


def qemu_lines(figs: dict, host: dict | None, budgets: dict) -> list[str]:
    """The QEMU section's lines: every figure says what it is and which budget
    gates it. The QEMU figures are Cortex-M4 (Thumb-2) instructions; the
    instruction budgets are host (x86-64 callgrind) instructions, a different
    instruction set, and are gated in the callgrind section: a QEMU figure is
    reported, never compared with them (docs/target.md, "QEMU")."""
    out = [f"Reported, not gated: the instruction budgets (typical {budgets['typical_instr']:,}, "
           f"worst {budgets['worst_instr']:,}) count host x86-64 instructions under callgrind and "
           f"are checked in the section above; these are Cortex-M4 instructions, not cycles"]
    for k, label in QEMU_NAMES.items():
        if k not in figs:
            continue
        budget = budgets["typical_instr"] if k == "typical" else budgets["worst_instr"]
        if host and k in host:
            gate = f"host {host[k]:,} vs budget {budget:,} above"
        else:
            gate = f"host figure not measured; budget {budget:,} is host instr"
        out.append(f"{label:<44} {figs[k]:>10} instr  (QEMU, not gated; {gate})")
    cpu = 168e6 / 200.0  # cycles per tick at 200 Hz on a 168 MHz core
    if "typical" in figs:
        worst = max(figs.values())
        out.append(f"at 1 instruction/cycle, 200 Hz, 168 MHz: typical {figs['typical'] / cpu * 100:.2f} %, "
                   f"worst {worst / cpu * 100:.2f} % of a tick")
    return out


def qemu(rep: Report, a) -> None:
    section("QEMU (qemu-system-arm -M netduinoplus2, an STM32F405)")
    script = ROOT / "tools" / "target" / "qemu_tick.py"
    if a.no_qemu:
        print("  SKIPPED (--no-qemu)")
        return
    if not script.exists():
        print("  not run: no QEMU image")
        return
    p = subprocess.run([sys.executable, str(script), "--build-dir", str(a.build_dir)], capture_output=True, text=True)
    rep.figures["qemu"] = {"rc": p.returncode, "out": p.stdout}
    figs = {k: int(v) for k, v in re.findall(r"^\s+(\w+)\s+(\d+) instructions$", p.stdout, re.M)}
    if p.returncode == 0 and figs:
        print("  " + p.stdout.strip().splitlines()[0])  # the machine line
        for line in qemu_lines(figs, rep.figures.get("instructions"), a.budgets):
            print("  " + line)
        return
    print("\n".join("  " + line for line in (p.stdout + p.stderr).strip().splitlines()))
    if p.returncode == 1:
        rep.failures.append("the QEMU run failed")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build-dir", type=Path, required=True)
    ap.add_argument("--elf", type=Path, required=True)
    ap.add_argument("--map", type=Path, required=True)
    ap.add_argument("--objdump", default="arm-none-eabi-objdump")
    ap.add_argument("--nm", default="arm-none-eabi-nm")
    ap.add_argument("--cc", default=shutil.which("arm-none-eabi-gcc"), help="cross compiler (twip_fw_t member sizes)")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--no-callgrind", action="store_true", help="skip the host instruction counts")
    ap.add_argument("--no-qemu", action="store_true")
    ap.add_argument("--budget", action="append", default=[], metavar="NAME=VALUE",
                    help=f"override a budget ({', '.join(tc.BUDGETS)})")
    ap.add_argument("--advisory", action="append", default=[], metavar="FIGURE",
                    help="report this figure (name prefix, e.g. 'flash') against its budget without failing")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    a = ap.parse_args(argv)
    budgets = dict(tc.BUDGETS)
    for kv in a.budget:
        k, _, v = kv.partition("=")
        if k not in budgets:
            ap.error(f"unknown budget {k}")
        budgets[k] = int(v)
    a.budgets = budgets
    rep = Report(a.advisory)
    print(f"twip target report: {a.elf}")
    memory(rep, a, budgets)
    doubles_and_heap(rep, a)
    stack(rep, a, budgets)
    callgrind(rep, a, budgets)
    qemu(rep, a)
    section("result")
    if a.json:
        a.json.write_text(json.dumps({"figures": rep.figures, "failures": rep.failures, "budgets": budgets},
                                     indent=1, default=str))
    for f in rep.advisories:
        print("  OVER BUDGET (advisory) " + f)
    if rep.failures:
        for f in rep.failures:
            print("  FAIL " + f)
        return 1
    print("  all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
