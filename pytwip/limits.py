"""The documented input limits of the command line (README, "Exit codes and limits").

A value beyond one of these is refused before anything runs, with one line on
stderr and exit status 2. No imports: the parser reads these at start-up.
"""


def read_capped(path, max_bytes: int) -> bytes:
    """The bytes of the file ``path``, read only up to ``max_bytes`` + 1 (so a huge
    file costs nothing). Raises ``IsADirectoryError``, ``FileNotFoundError`` or
    another ``OSError`` as ``open`` does, and ``OverflowError`` when the file holds
    more than ``max_bytes``: each caller words its own message."""
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise OverflowError(f"{path}: more than {max_bytes} bytes")
    return data


#: the longest run (simulated seconds after release) ``pytwip sil``/``compare``
#: and a study's ``duration_s`` accept: a run logs about 2 kB per control tick
#: (0.75 GB for 30 min at 200 Hz)
MAX_DURATION_S = 1800.0
#: the most control ticks after release ``run_sil`` logs (MAX_DURATION_S at the
#: default 200 Hz; a higher SYS_RATE_HZ gets a proportionally shorter run)
MAX_RUN_TICKS = 360_000
#: a ``--traj FILE.csv`` larger than this, or with more data rows, is refused
#: while it is read (the fit needs at most 64 cubic segments: resample the data)
MAX_PATH_FILE_BYTES = 2 * 1024 * 1024
MAX_PATH_ROWS = 20_000
#: a study file (``pytwip sweep``) larger than this is refused
MAX_STUDY_FILE_BYTES = 1024 * 1024
#: ``--wait-timeout`` (wall-clock seconds) at most one day
MAX_WAIT_TIMEOUT_S = 86_400.0
#: ``--jobs`` (worker processes) at most this many
MAX_JOBS = 256
#: ``pytwip bench --repeat`` at most this many
MAX_REPEAT = 100
#: ``pytwip sweep --runs`` at most this many runs per controller x trajectory
MAX_RUNS = 1_000_000
#: ``--seed``: 0 .. 2**32 - 1
MAX_SEED = 2 ** 32 - 1
