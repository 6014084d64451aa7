"""Host instructions of one parameter-name lookup, linear scan vs the sorted
index, for every name of the table (valgrind callgrind; docs/target.md).

    python tools/target/lookup_bench.py [--build-dir DIR]

DIR is a host build of firmware/ (default: /tmp/twip_lookup_bench, configured
and built here). The script compiles tools/target/lookupbench.c against its
libtwip.a, runs it under callgrind with one dump per lookup and prints the
mean / min / max per lookup of each method, the names at both ends and the
unknown names. Figures only: nothing is gated.
"""
import argparse
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def build(build_dir: Path) -> Path:
    if not (build_dir / "build.ninja").exists() and not (build_dir / "Makefile").exists():
        gen = ["-G", "Ninja"] if shutil.which("ninja") else []
        subprocess.run(["cmake", "-S", str(ROOT / "firmware"), "-B", str(build_dir), *gen,
                        "-DCMAKE_BUILD_TYPE=RelWithDebInfo", f"-DPython3_EXECUTABLE={sys.executable}"],
                       check=True, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", str(build_dir), "--target", "twip"], check=True,
                   stdout=subprocess.DEVNULL)
    exe = build_dir / "twip_lookupbench"
    subprocess.run(["cc", "-std=c11", "-O2", "-g", "-Wall", "-Wextra", "-Werror",
                    "-I", str(ROOT / "firmware" / "include"),
                    str(ROOT / "tools" / "target" / "lookupbench.c"), str(build_dir / "libtwip.a"),
                    "-lm", "-o", str(exe)], check=True)
    return exe


def run(exe: Path) -> dict:
    out = Path(tempfile.mkdtemp(prefix="twip_lookup_cg_"))
    try:
        p = subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no",
                            f"--callgrind-out-file={out / 'cg.out'}", str(exe)],
                           capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"lookupbench failed:\n{p.stdout}\n{p.stderr}")
        counts = {}
        for f in out.glob("cg.out.*"):
            text = f.read_text(errors="replace")
            desc = re.search(r"^desc: Trigger: Client Request: (\S+) (.*)$", text, re.M)
            total = re.search(r"^(?:summary|totals): (\d+)", text, re.M)
            if desc and total:
                counts[(desc.group(1), desc.group(2))] = int(total.group(1))
        return counts
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build-dir", type=Path, default=Path("/tmp/twip_lookup_bench"))
    a = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("needs valgrind")
    counts = run(build(a.build_dir))
    unknown = {"NO_SUCH_PARAM", "EST_YAW", "EST_YAW1", "AAAA", "ZZZZ", "(empty)"}
    print("host instructions per lookup (callgrind; the call only)")
    print(f"  {'method':8} {'names':>5} {'mean':>7} {'min':>6} {'max':>6}   unknown names (mean, max)")
    for method in ("linear", "sorted"):
        known = {n: c for (m, n), c in counts.items() if m == method and n not in unknown}
        unk = [c for (m, n), c in counts.items() if m == method and n in unknown]
        if not known:
            sys.exit(f"no {method} dumps")
        lo = min(known, key=known.get)
        hi = max(known, key=known.get)
        print(f"  {method:8} {len(known):5d} {statistics.mean(known.values()):7.0f} {known[lo]:6d} "
              f"{known[hi]:6d}   {statistics.mean(unk):.0f}, {max(unk)}"
              f"    (min {lo}, max {hi})")
    for name in ("TEL_ATT_HZ",):
        print(f"  {name} (the tickbench's PARAM_SET): linear {counts[('linear', name)]}, "
              f"sorted {counts[('sorted', name)]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
