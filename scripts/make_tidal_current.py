"""Write scenarios/tidal_m2.nc, the tidal current of scenarios/tidal_case1.toml, from
``plumecosim.mission.currents.TidalCurrent()`` (its formula and grid there).

    .venv/bin/python scripts/make_tidal_current.py          # write the file
    .venv/bin/python scripts/make_tidal_current.py --check  # exit 1 if the committed file's field differs

``tests/test_current_file.py`` checks that the committed file holds what the formula gives.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from plumecosim.mission.currents import TidalCurrent, read_current_file

ROOT = Path(__file__).resolve().parent.parent
TIDAL_FILE = ROOT / "scenarios" / "tidal_m2.nc"


def same_field(a: Path, b: Path) -> bool:
    """Whether two current files hold the same axes and values (bit for bit)."""
    fa, fb = read_current_file(a), read_current_file(b)
    return all(np.array_equal(getattr(fa, n), getattr(fb, n)) for n in ("x", "y", "time", "u", "v"))


def main(argv: list[str]) -> int:
    if "--check" in argv:
        with tempfile.TemporaryDirectory() as folder:
            fresh = TidalCurrent().write(Path(folder) / "tidal_m2.nc")
            if not TIDAL_FILE.is_file() or not same_field(fresh, TIDAL_FILE):
                print(f"{TIDAL_FILE}: stale; run scripts/make_tidal_current.py")
                return 1
        return 0
    TidalCurrent().write(TIDAL_FILE)
    print(f"{TIDAL_FILE}: written ({TIDAL_FILE.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
