#!/usr/bin/env python3
"""Seed corpus of the link fuzzer (fuzz/fuzz_link.c) generated with pymavlink's
dialect and pytwip.badframes: valid-CRC frames of every message the firmware
handles, unsigned and signed with the corpus key, command sequences (heartbeat,
arm, mode changes, joystick, parameters, key change) and every bug-class input.

    python fuzz/make_corpus.py OUT_DIR

Each file is: one configuration byte (fuzz_link.c: b % 3 = 0 factory, 1 keyed
with CORPUS_KEY, 2 keyed with a key the fuzzer does not know; 8 + (b // 3) % 85
bytes per tick) and the link bytes. The committed corpus fuzz/corpus/ is this
output merged with what the fuzzer found, minimised with -merge=1.
"""
import hashlib
import sys
from pathlib import Path

try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pytwip import badframes as bf  # noqa: E402


def cfg_byte(cfg: int, slice_len: int) -> bytes:
    return bytes([cfg + 3 * ((max(slice_len, 8) - 8) % 85)])


def seeds():
    msgs = bf.handled_messages()
    for cfg in (0, 1, 2):
        key = bf.CORPUS_KEY if cfg == 1 else None
        for sl in (8, 17, 64):
            s = bf.Signer(key)
            yield f"c{cfg}_s{sl}_all", cfg_byte(cfg, sl) + b"".join(s.frame(m) for m in msgs.values())
        for name, m in msgs.items():
            yield f"c{cfg}_{name}", cfg_byte(cfg, 64) + bf.Signer(key).frame(m)
        s = bf.Signer(key)
        seq = [msgs["heartbeat"], msgs["arm"], msgs["mode_track"], msgs["heartbeat"], msgs["mode_manual"],
               msgs["manual"], msgs["mode_balance"], msgs["disarm"]]
        yield f"c{cfg}_arm_track_manual", cfg_byte(cfg, 40) + b"".join(s.frame(m) for m in seq)
        s = bf.Signer(key)
        yield f"c{cfg}_param_stream", cfg_byte(cfg, 8) + s.frame(msgs["param_list"]) + s.frame(msgs["param_set"])
        for name, (data, _) in bf.bug_class_inputs(key if cfg == 1 else
                                                  (bf.CORPUS_KEY if cfg == 2 else None)).items():
            yield f"c{cfg}_bug_{name}", cfg_byte(cfg, 32) + data


def main(argv):
    out = Path(argv[1] if len(argv) > 1 else "corpus_seed")
    out.mkdir(parents=True, exist_ok=True)
    n = 0
    for name, data in seeds():
        (out / f"{name}-{hashlib.sha1(data).hexdigest()[:8]}").write_bytes(data)
        n += 1
    print(f"{n} seeds in {out}")


if __name__ == "__main__":
    main(sys.argv)
