"""Parsers and checks of the Cortex-M4F target image (docs/target.md).

Pure text processing, so every check can be unit-tested on synthetic objdump,
nm, map, .su and .ci text (tests/firmware/test_target.py). tools/target/report.py runs
the tools and prints the figures; tools/target/check.py is the checks alone.

Checks (each returns a list of human-readable failures, empty = pass):
  - double precision: a call to / a definition of a double-precision run-time
    routine (__aeabi_d*, __aeabi_f2d, __aeabi_[u]i2d, __aeabi_[u]l2d, the soft-fp
    __*df* routines) or a double-precision VFP instruction (any .f64 mnemonic).
  - heap: malloc, free, calloc, realloc, _sbrk, _malloc_r, _free_r, ... linked.
  - memory: flash and static RAM against their budgets.
  - stack: every frame and the worst-case tick depth against their budgets;
    recursion and unbounded indirect calls on the tick's call graph.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

# ---- budgets (issue 7's targets) ----------------------------------------------
BUDGETS = {
    "flash": 128 * 1024,         # bytes, whole image (sectors 0-4 of the F405: docs/target.md)
    "ram": 16 * 1024,            # bytes, static RAM (.data + .bss) incl. the MAVLink link
    "tick_stack": 2 * 1024,      # bytes, worst-case stack of one control tick (ISR entry incl.)
    "frame": 1024,               # bytes, largest single stack frame
    "typical_instr": 5000,       # host instructions, typical control tick
    "worst_instr": 25000,        # host instructions, worst control tick
    "double_ops": 0,
}

# ---- double precision ------------------------------------------------------------
_DOUBLE_HELPER = re.compile(
    r"^(?:__aeabi_d\w+|__aeabi_f2d|__aeabi_u?i2d|__aeabi_u?l2d"
    r"|__(?:add|sub|mul|div|neg)df3|__(?:eq|ne|lt|le|gt|ge|un|cmp)df2|__unorddf2"
    r"|__extendsfdf2|__truncdfsf2|__fix(?:uns)?dfs[id]|__fix(?:uns)?dfdi"
    r"|__float(?:un)?s[id]df|__float(?:un)?didf)$")
# a VFP/NEON data-processing or move instruction on double-precision operands
_F64_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(?:[0-9a-f]{2,8}\s+)+(v[a-z]+(?:\.[a-z0-9]+)*\.f64\b.*)$")
_FUNC_HDR = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_CALL = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{2,8}\s+)+(bl|blx|b|b\.w|b\.n|beq\.w|bne\.w|b[a-z]{2}\.w|b[a-z]{2})\s+([0-9a-f]+)\s+<([^>+]+)(\+0x[0-9a-f]+)?>")
_INDIRECT = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{2,8}\s+)+(blx|bx)\s+(r\d+|ip|sl|fp)\b")


def is_double_helper(name: str) -> bool:
    return bool(_DOUBLE_HELPER.match(name))


def double_ops_in_objdump(text: str) -> list[str]:
    """Double-precision instructions and calls to double helpers in objdump -d text."""
    found = []
    fn = "?"
    for line in text.splitlines():
        m = _FUNC_HDR.match(line)
        if m:
            fn = m.group(2)
            continue
        m = _F64_INSN.match(line)
        if m:
            found.append(f"{fn}: {m.group(1).strip()}")
            continue
        m = _CALL.match(line)
        if m and is_double_helper(m.group(4)) and m.group(4) != fn:
            found.append(f"{fn}: {m.group(2)} {m.group(4)}")
    return found


def nm_symbols(text: str) -> list[tuple[str, str]]:
    """(type letter, name) of every line of nm output ('U name' or 'addr T name')."""
    out = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and len(parts[-2]) == 1:
            out.append((parts[-2], parts[-1]))
    return out


def double_symbols_in_nm(text: str) -> list[str]:
    """Double-precision helpers defined in (linked into) or referenced by an object."""
    return sorted({f"{t} {n}" for t, n in nm_symbols(text) if is_double_helper(n)})


# ---- heap -------------------------------------------------------------------
HEAP_SYMBOLS = {"malloc", "free", "calloc", "realloc", "_sbrk", "_sbrk_r", "sbrk", "_malloc_r",
                "_free_r", "_calloc_r", "_realloc_r", "__malloc_lock", "memalign", "_memalign_r",
                "__malloc_av_", "aligned_alloc"}


def heap_symbols_in_nm(text: str) -> list[str]:
    return sorted({n for t, n in nm_symbols(text) if n in HEAP_SYMBOLS})


def vector_problems(nm_text: str) -> list[str]:
    """The image's vector table is at the flash origin and its handlers are
    the real ones (startup.c's weak aliases point to Default_Handler)."""
    addr = {}
    for line in nm_text.splitlines():
        parts = line.split()
        if len(parts) == 3:
            addr[parts[2]] = int(parts[0], 16)
    probs = []
    if addr.get("twip_vector_table") != FLASH_ORIGIN:
        probs.append("twip_vector_table missing or not at the flash origin 0x08000000")
    for h in ("Reset_Handler", "SysTick_Handler", "USART2_IRQHandler", "USART3_IRQHandler"):
        if h not in addr:
            probs.append(f"{h} missing")
        elif addr[h] == addr.get("Default_Handler"):
            probs.append(f"{h} is Default_Handler (its definition was not linked)")
    return probs


# ---- sections and memory ----------------------------------------------------
@dataclass
class Section:
    name: str
    size: int
    vma: int
    lma: int
    flags: str


_HDR = re.compile(r"^\s*\d+\s+(\S+)\s+([0-9a-f]+)\s+([0-9a-f]+)\s+([0-9a-f]+)\s+[0-9a-f]+\s+2\*\*\d+\s*$")


def sections_from_objdump_h(text: str) -> list[Section]:
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = _HDR.match(line)
        if m:
            flags = lines[i + 1].strip() if i + 1 < len(lines) else ""
            out.append(Section(m.group(1), int(m.group(2), 16), int(m.group(3), 16), int(m.group(4), 16), flags))
    return out


FLASH_ORIGIN, FLASH_LEN = 0x08000000, 1024 * 1024
RAM_ORIGIN, RAM_LEN = 0x20000000, 128 * 1024
CCM_ORIGIN, CCM_LEN = 0x10000000, 64 * 1024


def image_usage(sections: list[Section], stack_sections=(".stack",)) -> dict:
    """Flash (everything loaded into flash, .data's initial values included),
    static RAM (.data + .bss and every other allocated RAM section but the
    reserved stack) and the reserved stack."""
    flash = ram = stack = 0
    for s in sections:
        if "ALLOC" not in s.flags or s.size == 0:
            continue
        if "LOAD" in s.flags and FLASH_ORIGIN <= s.lma < FLASH_ORIGIN + FLASH_LEN:
            flash += s.size
        in_ram = RAM_ORIGIN <= s.vma < RAM_ORIGIN + RAM_LEN or CCM_ORIGIN <= s.vma < CCM_ORIGIN + CCM_LEN
        if in_ram:
            if s.name in stack_sections:
                stack += s.size
            else:
                ram += s.size
    return {"flash": flash, "ram": ram, "stack_reserved": stack}


# ---- the map file: per-module sizes ------------------------------------------
_MAP_ONELINE = re.compile(r"^ (\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")
_MAP_NAMEONLY = re.compile(r"^ (\S+)$")
_MAP_CONT = re.compile(r"^\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")


def _kind(section: str) -> str | None:
    s = section
    if s.startswith((".text", ".isr_vector", ".glue_7", ".vfp11_veneer", ".v4_bx", ".ARM.exidx", ".ARM.extab")):
        return "text"
    if s.startswith(".rodata"):
        return "rodata"
    if s.startswith(".data"):
        return "data"
    if s.startswith((".bss", "COMMON")):
        return "bss"
    return None


def module_name(obj: str) -> str:
    """'../libtwip.a(twip.c.obj)' -> 'twip.c'; newlib/libgcc members keep their archive:
    '.../libm.a(lib_a-sf_sin.o)' -> 'libm.a(sf_sin)'."""
    obj = obj.strip()
    m = re.match(r"^(?:.*/)?([^/(]+)\(([^)]+)\)$", obj)
    if m:
        arch, mem = m.group(1), m.group(2)
        mem = re.sub(r"^lib_a-", "", mem)
        mem = re.sub(r"\.(c\.)?o(bj)?$", "", mem)
        if arch == "libtwip.a":
            return mem + ".c" if not mem.endswith(".c") else mem
        return f"{arch}({mem})"
    base = obj.rsplit("/", 1)[-1]
    return re.sub(r"\.o(bj)?$", "", base)


def module_sizes(map_text: str) -> dict[str, dict[str, int]]:
    """Per object file: text, rodata, data, bss bytes of the input sections
    kept in the image (the 'Linker script and memory map' part of the map)."""
    start = map_text.find("Linker script and memory map")
    text = map_text[start:] if start >= 0 else map_text
    out: dict[str, dict[str, int]] = {}
    pending = None
    for line in text.splitlines():
        if line.startswith("OUTPUT(") or line.startswith("/DISCARD/"):
            break
        m = _MAP_ONELINE.match(line)
        if m:
            sec, addr, size, obj = m.group(1), int(m.group(2), 16), int(m.group(3), 16), m.group(4)
            pending = None
        else:
            m = _MAP_NAMEONLY.match(line)
            if m:
                pending = m.group(1)
                continue
            m = _MAP_CONT.match(line)
            if not (m and pending):
                pending = None
                continue
            sec, addr, size, obj = pending, int(m.group(1), 16), int(m.group(2), 16), m.group(3)
            pending = None
        kind = _kind(sec)
        if kind is None or size == 0 or addr == 0 or obj.startswith("load address"):
            continue
        mod = module_name(obj)
        d = out.setdefault(mod, {"text": 0, "rodata": 0, "data": 0, "bss": 0})
        d[kind] += size
    return out


def group_modules(mods: dict[str, dict[str, int]]) -> dict[str, dict[str, int]]:
    """newlib/libgcc members summed per archive ('libm.a (newlib)')."""
    out: dict[str, dict[str, int]] = {}
    for name, d in mods.items():
        m = re.match(r"^(lib\w+\.a)\(", name)
        key = f"{m.group(1)} (toolchain)" if m else name
        g = out.setdefault(key, {"text": 0, "rodata": 0, "data": 0, "bss": 0})
        for k, v in d.items():
            g[k] += v
    return out


# ---- stack: .su files, call graph, worst-case depth --------------------------
@dataclass
class Func:
    name: str
    addr: int
    frame: int | None = None       # bytes, from .su (None: not known)
    frame_src: str = ""            # 'su', 'su-dynamic', 'prologue' (push/sub sp scan)
    frame_est: int = 0             # bytes pushed / reserved anywhere in the body
    calls: set[str] = field(default_factory=set)
    indirect: list[str] = field(default_factory=list)  # addresses of indirect calls


def parse_su(text: str, source_hint: str = "") -> list[tuple[str, str, int, str]]:
    """(file, function, bytes, qualifier) per line of a GCC .su file."""
    out = []
    for line in text.splitlines():
        parts = line.rsplit("\t", 2)
        if len(parts) != 3:
            continue
        loc, size, qual = parts
        fn = loc.rsplit(":", 1)[-1]
        fn = fn.split(".", 1)[0] if "." in fn else fn  # send_text.constprop -> send_text
        path = loc.split(":", 1)[0]
        out.append((path, fn, int(size), qual.strip()))
    return out


_PUSH = re.compile(r"\b(push|stmdb)(?:\.w)?\s+(?:sp!,\s*)?\{([^}]*)\}")
_VPUSH = re.compile(r"\bvpush\s+\{([^}]*)\}")
_SUBSP = re.compile(r"\bsub(?:\.w|w)?\s+sp,\s*(?:sp,\s*)?#(\d+)")


def _reg_count(lst: str) -> int:
    n = 0
    for part in lst.split(","):
        part = part.strip()
        m = re.match(r"^([rsd])(\d+)-[rsd](\d+)$", part)
        if m:
            n += (int(m.group(3)) - int(m.group(2)) + 1) * (2 if m.group(1) == "d" else 1)
        elif part:
            n += 2 if part.startswith("d") else 1
    return n


def parse_objdump_functions(text: str) -> dict[str, Func]:
    """Functions of objdump -d text with their direct calls/tail calls (to another
    function's entry), indirect calls, and a prologue-based frame estimate."""
    funcs: dict[str, Func] = {}
    by_addr: dict[int, str] = {}
    cur: Func | None = None
    est = 0
    for line in text.splitlines():
        m = _FUNC_HDR.match(line)
        if m:
            if cur is not None:
                cur.frame_est = est
            cur = Func(m.group(2), int(m.group(1), 16))
            funcs[cur.name] = cur
            by_addr[cur.addr] = cur.name
            est = 0
            continue
        if cur is None or not re.match(r"^\s*[0-9a-f]+:", line):
            continue
        # every push / vpush / sub sp of the body, summed: shrink-wrapped code
        # pushes after its early exits, so this is an upper bound of the frame
        pm = _PUSH.search(line)
        if pm:
            est += 4 * _reg_count(pm.group(2))
        vm = _VPUSH.search(line)
        if vm:
            est += 4 * _reg_count(vm.group(1))
        sm = _SUBSP.search(line)
        if sm:
            est += int(sm.group(1))
        cm = _CALL.match(line)
        if cm:
            mnem, target, off = cm.group(2), cm.group(4), cm.group(5)
            if target != cur.name and off is None:
                if mnem in ("bl", "blx") or mnem.startswith("b"):
                    cur.calls.add(target)
            continue
        im = _INDIRECT.match(line)
        if im and not (im.group(2) == "bx" and im.group(3) == "lr"):
            cur.indirect.append(f"{im.group(1)} {im.group(2)} {im.group(3)}")
    if cur is not None:
        cur.frame_est = est
    # a 'b' to the start of another function is a tail call; a 'b' to a
    # function-local label was already excluded by the +offset test
    for f in funcs.values():
        f.calls = {c for c in f.calls if c in funcs}
    return funcs


def apply_su(funcs: dict[str, Func], su_entries: list[tuple[str, str, int, str]],
             func_files: dict[str, str] | None = None) -> None:
    """Set each function's frame from the .su entries: by name; a name defined
    in several files (static functions) takes the largest (a safe bound)."""
    best: dict[str, tuple[int, str]] = {}
    for _path, fn, size, qual in su_entries:
        src = "su" if qual.startswith("static") else "su-dynamic"
        if fn not in best or size > best[fn][0]:
            best[fn] = (size, src)
    for f in funcs.values():
        base = f.name.split(".", 1)[0]
        if base in best:
            f.frame, f.frame_src = best[base]
        else:
            f.frame, f.frame_src = f.frame_est, "prologue"


@dataclass
class StackResult:
    root: str
    depth: int
    path: list[str]
    recursion: list[list[str]]
    indirect: list[str]
    unknown: list[str]


def worst_stack(funcs: dict[str, Func], root: str, allowed_indirect: dict[str, str] | None = None,
                entry_bytes: int = 0) -> StackResult:
    """Deepest path from root: sum of frames (+ entry_bytes for an exception
    entry). Cycles are recursion (reported; the cycle is not followed);
    indirect calls not listed in allowed_indirect (function -> why bounded) are reported."""
    allowed_indirect = allowed_indirect or {}
    memo: dict[str, tuple[int, list[str]]] = {}
    recursion: list[list[str]] = []
    indirect: list[str] = []
    unknown: set[str] = set()
    onstack: list[str] = []

    def visit(name: str) -> tuple[int, list[str]]:
        if name in memo:
            return memo[name]
        if name in onstack:
            recursion.append(onstack[onstack.index(name):] + [name])
            return 0, []
        f = funcs.get(name)
        if f is None:
            unknown.add(name)
            return 0, [name]
        onstack.append(name)
        best = (0, [])
        for c in sorted(f.calls):
            d = visit(c)
            if d[0] > best[0]:
                best = d
        for site in f.indirect:
            if name not in allowed_indirect:
                indirect.append(f"{name}: {site}")
        onstack.pop()
        frame = f.frame or 0
        memo[name] = (frame + best[0], [name] + best[1])
        return memo[name]

    if root not in funcs:
        return StackResult(root, 0, [], [], [], [root])
    depth, path = visit(root)
    return StackResult(root, depth + entry_bytes, path, recursion, sorted(set(indirect)), sorted(unknown))


def parse_ci_indirect(text: str) -> list[str]:
    """Functions with an edge to GCC's __indirect_call placeholder in a .ci file."""
    return sorted(set(re.findall(r'sourcename: "(?:[^"]*:)?([^":]+)" targetname: "__indirect_call"', text)))


# ---- callgrind output --------------------------------------------------------
def callgrind_total(text: str) -> int | None:
    """Total Ir of a callgrind.out file ('summary:' or 'totals:' line)."""
    for key in ("totals:", "summary:"):
        for line in text.splitlines():
            if line.startswith(key):
                return int(line.split()[1])
    return None


def callgrind_trigger(text: str) -> str:
    for line in text.splitlines():
        if line.startswith("desc: Trigger:"):
            return line.split("Trigger:", 1)[1].strip()
    return ""


KEYED_FAMILIES = ("keyed_combined", "keyed_worst")
_SEQ = re.compile(r"^(keyed_\w+?)_j(\d+)_t(\d+)$")


def keyed_families(counts: dict) -> dict:
    """The keyed tick sequences (tickbench.c: "<family>_j<offset>_t<tick>")
    reduced to their most costly tick per family, plus where it was:
    {"keyed_combined": max, ..., "keyed_seq": {family: {ticks, runs, argmax}}}."""
    fam: dict = {}
    for name, v in counts.items():
        m = _SEQ.match(name) if isinstance(name, str) else None
        if m and v is not None:
            fam.setdefault(m.group(1), {})[name] = (int(m.group(2)), v)
    out: dict = {"keyed_seq": {}}
    for f, seq in fam.items():
        argmax = max(seq, key=lambda n: seq[n][1])
        out[f] = seq[argmax][1]
        out["keyed_seq"][f] = {"ticks": len(seq), "runs": len({j for j, _ in seq.values()}), "argmax": argmax}
    return out


def check_budget(name: str, value: int, budget: int) -> list[str]:
    return [] if value <= budget else [f"{name}: {value} > budget {budget}"]


def read(path: Path) -> str:
    return Path(path).read_text(errors="replace")
