"""The reader fuzz tests (tests/test_fuzz_readers.py) with many more, random, examples.

    python benchmarks/fuzz_readers.py [examples per test, default 400]

CI runs the same tests with 25 derandomized examples each. This prints the cases tried per
reader and the pytest outcome (an escape is a failing test, printed with its input).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    os.environ["FFINIT_FUZZ_EXAMPLES"] = str(n)
    os.environ["FFINIT_FUZZ_RANDOM"] = "1"
    import pytest

    t0 = time.perf_counter()
    code = pytest.main(
        ["-q", "-p", "no:cacheprovider", str(ROOT / "tests" / "test_fuzz_readers.py")]
    )
    mod = sys.modules.get("test_fuzz_readers")
    cases = dict(sorted(mod.CASES.items())) if mod is not None else {}
    print(f"\n{n} examples per test, {time.perf_counter() - t0:.0f} s, pytest exit {code}")
    print(f"{'reader':42s} cases")
    for reader, count in cases.items():
        print(f"{reader:42s} {count}")
    print(f"{'total':42s} {sum(cases.values())}")
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
