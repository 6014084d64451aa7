"""The Cortex-M4F target build (issue 7, docs/target.md): the checks of
tools/target/targetcheck.py on synthetic tool output and on real objects that
break them, the STM32F405 image's symbols, and the host tick driver under
callgrind. Tests needing arm-none-eabi-gcc / valgrind skip when those are not
installed; .ci/run installs both."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from twiptest import ROOT

sys.path.insert(0, str(ROOT / "tools" / "target"))
import targetcheck as tc  # noqa: E402

ARM_GCC = shutil.which("arm-none-eabi-gcc")
ARM_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os"]
needs_arm = pytest.mark.skipif(ARM_GCC is None or shutil.which("cmake") is None,
                               reason="needs arm-none-eabi-gcc (apt-get install gcc-arm-none-eabi "
                                      "libnewlib-arm-none-eabi) and cmake")

# ---- the checker on synthetic text ---------------------------------------------

OBJDUMP_DOUBLE = """
08000100 <f>:
 8000100:	b508      	push	{r3, lr}
 8000102:	f000 f801 	bl	8000108 <__aeabi_f2d>
 8000106:	ee30 0b01 	vadd.f64	d0, d0, d1
 8000108:	bd08      	pop	{r3, pc}
"""
OBJDUMP_FLOAT = """
08000100 <g>:
 8000100:	ee30 0a20 	vadd.f32	s0, s0, s1
 8000104:	ed2d 8b02 	vpush	{d8}
 8000108:	f000 f801 	bl	8000200 <sinf>
 800010c:	4770      	bx	lr
"""


def test_double_ops_found_in_objdump_text():
    hits = tc.double_ops_in_objdump(OBJDUMP_DOUBLE)
    assert any("__aeabi_f2d" in h for h in hits)
    assert any("vadd.f64" in h for h in hits)
    assert tc.double_ops_in_objdump(OBJDUMP_FLOAT) == []   # f32 and a vpush of d8 are not double math


def test_double_helpers_and_heap_in_nm_text():
    nm = "         U __aeabi_dmul\n08000010 T twip_step\n08000200 T __adddf3\n08000300 T _sbrk\n         U malloc\n"
    assert tc.double_symbols_in_nm(nm) == ["T __adddf3", "U __aeabi_dmul"]
    assert tc.heap_symbols_in_nm(nm) == ["_sbrk", "malloc"]
    assert tc.heap_symbols_in_nm("08000010 T twip_step\n08000020 T memcpy\n") == []
    assert not tc.is_double_helper("__aeabi_fadd") and not tc.is_double_helper("__aeabi_uldivmod")
    for n in ("__aeabi_dadd", "__aeabi_d2f", "__aeabi_i2d", "__aeabi_ul2d", "__muldf3", "__extendsfdf2"):
        assert tc.is_double_helper(n), n


MAP = """
Discarded input sections

 .text.unused   0x00000000       0x40 ../libtwip.a(uwb.c.obj)

Linker script and memory map

 .isr_vector    0x08000000      0x188 CMakeFiles/firmware.elf.dir/startup.c.obj
 .text.twip_step
                0x08000188      0x7c0 ../libtwip.a(twip.c.obj)
 .rodata.k_params
                0x08000948      0xf34 ../libtwip.a(twip.c.obj)
 .text          0x08001880       0x30 /usr/lib/arm-none-eabi/lib/thumb/v7e-m+fp/hard/libm.a(lib_a-sf_sin.o)
 .data.x        0x20000000        0x8 ../libtwip.a(link.c.obj)
 .bss.s_fw      0x20000008     0x2288 CMakeFiles/firmware.elf.dir/main.c.obj
OUTPUT(firmware.elf elf32-littlearm)
"""


def test_module_sizes_from_the_map():
    mods = tc.module_sizes(MAP)
    assert mods["twip.c"] == {"text": 0x7C0, "rodata": 0xF34, "data": 0, "bss": 0}
    assert mods["startup.c"]["text"] == 0x188
    assert mods["main.c"]["bss"] == 0x2288 and mods["link.c"]["data"] == 8
    assert mods["libm.a(sf_sin)"]["text"] == 0x30
    assert "uwb.c" not in mods                       # discarded sections do not count
    assert tc.group_modules(mods)["libm.a (toolchain)"]["text"] == 0x30


def test_image_usage_and_budget_check():
    hdr = """
Idx Name          Size      VMA       LMA       File off  Algn
  0 .isr_vector   00000188  08000000  08000000  00010000  2**2
                  CONTENTS, ALLOC, LOAD, READONLY, DATA
  1 .text         00010000  08000188  08000188  00010188  2**3
                  CONTENTS, ALLOC, LOAD, READONLY, CODE
  2 .data         00000100  20000000  08010188  00020000  2**3
                  CONTENTS, ALLOC, LOAD, DATA
  3 .bss          00003f00  20000100  08010288  00020100  2**3
                  ALLOC
  4 .stack        00001000  20004000  08010288  00020100  2**3
                  ALLOC
"""
    use = tc.image_usage(tc.sections_from_objdump_h(hdr))
    assert use == {"flash": 0x188 + 0x10000 + 0x100, "ram": 0x100 + 0x3F00, "stack_reserved": 0x1000}
    assert tc.check_budget("flash", use["flash"], 64 * 1024)          # 65,928 B: over
    assert tc.check_budget("ram", use["ram"], 16 * 1024) == []        # exactly 16 KiB: within


GRAPH = """
08000000 <root>:
 8000000:	b510      	push	{r4, lr}
 8000002:	b090      	sub	sp, #64	@ 0x40
 8000004:	f000 f801 	bl	8000010 <a>
 8000008:	f000 f801 	bl	8000020 <b>
 800000c:	bd10      	pop	{r4, pc}
08000010 <a>:
 8000010:	b500      	push	{lr}
 8000012:	f7ff fff5 	bl	8000000 <root>
 8000016:	bd00      	pop	{pc}
08000020 <b>:
 8000020:	b5f0      	push	{r4, r5, r6, r7, lr}
 8000022:	4798      	blx	r3
 8000024:	e7fe      	b.n	8000024 <b+0x4>
 8000026:	bdf0      	pop	{r4, r5, r6, r7, pc}
"""


def test_stack_depth_recursion_and_indirect_calls():
    funcs = tc.parse_objdump_functions(GRAPH)
    assert funcs["root"].calls == {"a", "b"} and funcs["b"].calls == set()   # b+0x4 is a local branch
    tc.apply_su(funcs, [("x.c", "root", 100, "static")])
    assert funcs["root"].frame == 100 and funcs["root"].frame_src == "su"
    assert funcs["b"].frame == 20 and funcs["b"].frame_src == "prologue"      # push of 5 registers
    r = tc.worst_stack(funcs, "root", entry_bytes=108)
    assert r.depth == 100 + 20 + 108 and r.path == ["root", "b"]
    assert r.recursion == [["root", "a", "root"]]
    assert r.indirect == ["b: 8000022 blx r3"]
    assert tc.worst_stack(funcs, "root", {"b": "bounded"}).indirect == []


def test_su_and_ci_parsing():
    su = "/w/src/link.c:278:13:send_text.constprop\t192\tstatic\n/w/src/x.c:1:1:vla\t32\tdynamic\n"
    assert tc.parse_su(su) == [("/w/src/link.c", "send_text", 192, "static"), ("/w/src/x.c", "vla", 32, "dynamic")]
    ci = 'edge: { sourcename: "twip_link_poll" targetname: "__indirect_call" label: "h.h:800:10" }\n' \
         'edge: { sourcename: "/w/board.c:rd" targetname: "__indirect_call" label: "b.c:60:19" }\n'
    assert tc.parse_ci_indirect(ci) == ["rd", "twip_link_poll"]


def test_vector_table_problems():
    good = "08000000 R twip_vector_table\n08000300 T Reset_Handler\n08000310 T Default_Handler\n" \
           "08000400 T SysTick_Handler\n08000500 T USART2_IRQHandler\n08000510 T USART3_IRQHandler\n"
    assert tc.vector_problems(good) == []
    weak = good.replace("08000400 T SysTick_Handler", "08000310 W SysTick_Handler")
    assert tc.vector_problems(weak) == ["SysTick_Handler is Default_Handler (its definition was not linked)"]
    assert tc.vector_problems(good.replace("twip_vector_table", "other"))


def test_callgrind_output_parsing():
    text = "version: 1\ndesc: Trigger: Client Request: typical\nevents: Ir\nsummary: 3432\ntotals: 3432\n"
    assert tc.callgrind_total(text) == 3432 and tc.callgrind_trigger(text) == "Client Request: typical"


# ---- the checker on real Cortex-M4F objects ------------------------------------

def _arm(tmp_path, src, name, link=False):
    c = tmp_path / f"{name}.c"
    c.write_text(src)
    out = tmp_path / (f"{name}.elf" if link else f"{name}.o")
    cmd = [ARM_GCC, *ARM_FLAGS, "-ffunction-sections", str(c), "-o", str(out)]
    if not link:
        cmd.insert(1, "-c")
    else:
        cmd += ["-nostartfiles", "-Wl,--entry=entry", "-specs=nosys.specs", "-Wl,--no-warn-rwx-segments"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def _tool(name, *args):
    return subprocess.run([f"arm-none-eabi-{name}", *args], check=True, capture_output=True, text=True).stdout


@pytest.mark.slow
@needs_arm
def test_checker_fails_on_a_real_double_op_and_passes_float(tmp_path):
    # a float times a double constant (1.1 is not exact in float): promoted
    dbl = _arm(tmp_path, "float promo(float x) { return (float)(x * 1.1); }\n", "dbl")
    calls = tc.double_ops_in_objdump(_tool("objdump", "-d", str(dbl)))
    assert any("bl __aeabi_f2d" in h for h in calls) and any("bl __aeabi_dmul" in h for h in calls), calls
    assert "U __aeabi_d2f" in tc.double_symbols_in_nm(_tool("nm", str(dbl)))
    flt = _arm(tmp_path, "#include <math.h>\nfloat f(float x) { return sinf(x) * 2.0f; }\n", "flt")
    assert tc.double_ops_in_objdump(_tool("objdump", "-d", str(flt))) == []
    assert tc.double_symbols_in_nm(_tool("nm", str(flt))) == []


@needs_arm
def test_checker_fails_on_a_linked_malloc(tmp_path):
    elf = _arm(tmp_path, "#include <stdlib.h>\nvoid *p;\nvoid entry(void) { p = malloc(16); free(p); for (;;) {} }\n",
               "heap", link=True)
    found = tc.heap_symbols_in_nm(_tool("nm", str(elf)))
    assert "malloc" in found and "_sbrk" in found


# ---- the image ---------------------------------------------------------------------

def _cmake_version():
    out = subprocess.run(["cmake", "--version"], capture_output=True, text=True).stdout
    m = re.search(r"(\d+)\.(\d+)", out)
    return (int(m.group(1)), int(m.group(2))) if m else (0, 0)


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    if ARM_GCC is None or shutil.which("cmake") is None:
        pytest.skip("needs arm-none-eabi-gcc and cmake")
    if _cmake_version() < (3, 21):
        pytest.skip("the target project needs CMake >= 3.21 (pip install cmake)")
    b = tmp_path_factory.mktemp("m4f")
    _configure(b, "MinSizeRel")
    subprocess.run(["cmake", "--build", str(b), "--target", "firmware.elf", "firmware_qemu.elf"],
                   check=True, capture_output=True)
    return b


def _configure(b, build_type):
    subprocess.run(["cmake", "-S", str(ROOT), "-B", str(b), f"-DCMAKE_TOOLCHAIN_FILE={ROOT}/cmake/arm-none-eabi.cmake",
                    f"-DCMAKE_BUILD_TYPE={build_type}", f"-DPython3_EXECUTABLE={sys.executable}",
                    "-DCMAKE_EXPORT_COMPILE_COMMANDS=ON"],
                   check=True, capture_output=True)


def _compile_flags(b, source):
    """The compile command of one firmware source in build tree b, as a list."""
    import json
    import shlex
    cmds = json.loads((b / "compile_commands.json").read_text())
    hits = [e["command"] for e in cmds if Path(e["file"]).name == source]
    assert len(hits) == 1, hits
    return shlex.split(hits[0])


@pytest.mark.slow
@needs_arm
@pytest.mark.skipif(shutil.which("cmake") is None or _cmake_version() < (3, 21), reason="needs CMake >= 3.21")
def test_the_variants_compile_at_their_own_optimisation_level(tmp_path):
    # the last -O on the command line is the one GCC uses; CMake appends its
    # own -O3 to a toolchain's CMAKE_C_FLAGS_RELEASE_INIT, which had made the
    # "-O2" variant an -O3 one
    for build_type, level in (("MinSizeRel", "-Os"), ("Release", "-O2")):
        b = tmp_path / build_type
        _configure(b, build_type)
        for src in ("twip.c", "link.c", "uwb.c", "main.c"):
            opts = [f for f in _compile_flags(b, src) if re.fullmatch(r"-O[0-3sgz]?|-Ofast", f)]
            assert opts and opts[-1] == level and set(opts) == {level}, (build_type, src, opts)
        assert "-DTWIP_PARAM_DOCS=0" in _compile_flags(b, "twip.c")


def test_both_presets_gate_every_check_and_ci_builds_both():
    import json
    presets = json.loads((ROOT / "CMakePresets.json").read_text())
    names = [p["name"] for p in presets["configurePresets"]]
    assert names == ["cortex-m4f", "cortex-m4f-o2"]
    for p in presets["configurePresets"]:   # no figure reported as advisory
        assert "--advisory" not in p.get("cacheVariables", {}).get("TWIP_REPORT_ARGS", ""), p["name"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^for preset in cortex-m4f cortex-m4f-o2; do$", ci, re.M)
    assert 'cmake --preset "$preset" && cmake --build --preset "$preset"' in ci


@pytest.mark.slow
def test_image_has_no_parameter_descriptions_but_the_host_library_does(image):
    # TWIP_PARAM_DOCS is OFF in the image: every name and unit is in the flashed
    # bytes, no description is; the host/Python build keeps them all
    from pytwip.firmware import Firmware
    rows = Firmware.param_table()
    assert len(rows) > 100 and all(r["desc"] for r in rows)
    blob = (image / "firmware" / "target" / "firmware.bin").read_bytes()
    for r in rows:
        assert r["name"].encode() + b"\0" in blob, r["name"]
        assert r["unit"].encode() + b"\0" in blob, r["unit"]
    present = [r["name"] for r in rows if r["desc"].encode() in blob]
    assert present == [], present
    flags = _compile_flags(image, "twip.c")
    assert "-DTWIP_PARAM_DOCS=0" in flags


@pytest.mark.slow
def test_image_has_the_vector_table_and_no_heap_or_double(image):
    elf = image / "firmware" / "target" / "firmware.elf"
    for ext in ("bin", "hex", "map"):
        assert (elf.parent / f"firmware.{ext}").stat().st_size > 0
    nm = _tool("nm", str(elf))
    assert tc.vector_problems(nm) == []
    names = {n for _t, n in tc.nm_symbols(nm)}
    assert {"twip_vector_table", "Reset_Handler", "SysTick_Handler", "twip_step", "twip_link_rx"} <= names
    assert tc.heap_symbols_in_nm(nm) == []
    assert tc.double_symbols_in_nm(nm) == []
    assert tc.double_ops_in_objdump(_tool("objdump", "-d", str(elf))) == []
    # no 64-bit division either (libgcc's __aeabi_uldivmod: 700 B and a slow
    # bit loop; time_boot_ms and the drop rate are computed in 32-bit steps)
    assert not names & {"__aeabi_uldivmod", "__aeabi_ldivmod", "__udivmoddi4", "__divmoddi4"}
    head = _tool("objdump", "-h", str(elf))
    assert re.search(r"\.isr_vector\s+[0-9a-f]+\s+08000000", head)


def _report(image, *extra):
    t = image / "firmware" / "target"
    return subprocess.run([sys.executable, str(ROOT / "tools/target/report.py"), "--build-dir", str(image),
                           "--elf", str(t / "firmware.elf"), "--map", str(t / "firmware.map"),
                           "--no-callgrind", "--no-qemu", *extra], capture_output=True, text=True)


@pytest.mark.slow
def test_report_passes_on_the_image_and_fails_over_budget(image):
    ok = _report(image)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "all checks passed" in ok.stdout and "worst stack from SysTick_Handler" in ok.stdout
    for budget in ("flash=1024", "ram=1024", "tick_stack=256", "frame=64"):
        bad = _report(image, "--budget", budget)
        assert bad.returncode == 1 and "OVER BUDGET" in bad.stdout, budget


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("qemu-system-arm") is None, reason="needs qemu-system-arm")
def test_tick_scenarios_run_on_qemu_stm32f405(image):
    p = subprocess.run([sys.executable, str(ROOT / "tools/target/qemu_tick.py"), "--build-dir", str(image)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    n = {k: int(v) for k, v in re.findall(r"^\s+(\w+)\s+(\d+) instructions$", p.stdout, re.M)}
    assert set(n) == {"typical", "uwb1", "uwb4", "mavlink", "combined", "worst", "keyed_combined", "keyed_worst"}
    assert n["uwb4"] < n["keyed_combined"] <= n["keyed_worst"]
    assert n["typical"] < n["uwb1"] < n["uwb4"] < n["combined"] < n["worst"]
    assert n["typical"] < n["mavlink"] < n["combined"]


# ---- host instruction counts ---------------------------------------------------------

@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None or shutil.which("cmake") is None,
                    reason="needs valgrind (apt-get install valgrind) and cmake")
def test_tick_driver_runs_under_callgrind(tmp_path):
    b = tmp_path / "host"
    subprocess.run(["cmake", "-S", str(ROOT / "firmware"), "-B", str(b), "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
                    "-DTWIP_TICKBENCH=ON", f"-DPython3_EXECUTABLE={sys.executable}"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(b), "--target", "twip_tickbench"], check=True, capture_output=True)
    import report  # tools/target/report.py
    counts = report.tickbench_counts(b / "twip_tickbench")
    assert all("as expected" in line for line in counts["driver_log"]), counts["driver_log"]
    # more work costs more instructions; the budgets are the issue's
    assert counts["typical"] < counts["uwb1"] < counts["uwb4"]
    assert counts["typical"] < counts["mavlink"] < counts["combined"] < counts["worst"]
    assert counts["uwb4"] < counts["combined"]
    assert counts["typical"] <= tc.BUDGETS["typical_instr"]
    assert max(counts[k] for k in ("uwb1", "uwb4", "mavlink", "combined", "worst")) <= tc.BUDGETS["worst_instr"]
    # signed (time-sliced SHA-256): every tick of the keyed sequences has four
    # ranges and one compression at most, and all of them are within the budget
    assert counts["uwb4"] < counts["keyed_combined"] <= counts["keyed_worst"] <= tc.BUDGETS["worst_instr"]
    seq = counts["keyed_seq"]
    assert seq["keyed_combined"]["runs"] == 4 and seq["keyed_combined"]["ticks"] >= 4 * 4
    assert seq["keyed_worst"]["ticks"] > seq["keyed_combined"]["ticks"]


def test_keyed_sequences_reduce_to_their_worst_tick():
    counts = {"typical": 10, "keyed_worst_j0_t0": 5, "keyed_worst_j0_t1": 9, "keyed_worst_j1_t0": 7,
              "keyed_combined_j0_t0": 3, "keyed_combined_j2_t4": 4}
    fam = tc.keyed_families(counts)
    assert fam["keyed_worst"] == 9 and fam["keyed_combined"] == 4
    assert fam["keyed_seq"]["keyed_worst"] == {"ticks": 3, "runs": 2, "argmax": "keyed_worst_j0_t1"}
    assert fam["keyed_seq"]["keyed_combined"]["runs"] == 2
    assert "typical" not in fam


def test_report_qemu_lines_name_the_budget_they_are_not_gated_against():
    """A QEMU figure above a host budget (27,529 Thumb-2 instructions against the
    25,000 host-callgrind budget) must not read as a pass or a failure of that
    budget: every line says it is not gated and shows the host figure that is."""
    import report  # tools/target/report.py
    figs = {"typical": 4557, "uwb4": 13605, "worst": 27529}
    host = {"typical": 3639, "uwb4": 10782, "worst": 21188}
    lines = report.qemu_lines(figs, host, dict(tc.BUDGETS))
    assert "not gated" in lines[0] and "callgrind" in lines[0]
    body = [ln for ln in lines if " instr  (QEMU" in ln]
    assert len(body) == 3
    for ln in body:
        assert "not gated" in ln and " OK" not in ln and "OVER BUDGET" not in ln
    worst = next(ln for ln in body if "27529" in ln)
    assert "host 21,188 vs budget 25,000" in worst
    assert "host 3,639 vs budget 5,000" in next(ln for ln in body if "4557" in ln)
    assert "worst 3.28 % of a tick" in lines[-1]
