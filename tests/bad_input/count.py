"""Count the bad-input campaign's malformed inputs by kind, from pytest's collection:

    python tests/bad_input/count.py

Every collected case of ``tests/bad_input/test_KIND.py`` is one malformed input, except the
property-based fuzzers (``test_fuzz_*``, each many generated inputs) and the good inputs that show the
suite's fixtures load (``test_good_*``, ``test_the_*``), which are counted apart."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    out = subprocess.run([sys.executable, "-m", "pytest", str(HERE), "--collect-only", "-q", "-p", "no:cacheprovider"],
                         capture_output=True, text=True, check=True, cwd=HERE.parents[1]).stdout
    bad, fuzz, good = Counter(), Counter(), Counter()
    for line in out.splitlines():
        if "::" not in line:
            continue
        file, test = line.split("::", 1)
        kind = Path(file).stem.removeprefix("test_").replace("_", " ")
        name = test.split("[", 1)[0]
        tally = fuzz if name.startswith("test_fuzz") else good if name.startswith(("test_good", "test_the_")) else bad
        tally[kind] += 1
    print("| kind | malformed inputs | fuzzers |\n|---|---|---|")
    for kind in sorted(bad):
        print(f"| {kind} | {bad[kind]} | {fuzz[kind]} |")
    print(f"| all | {sum(bad.values())} | {sum(fuzz.values())} |")
    print(f"\n(and {sum(good.values())} good inputs that show the fixtures are valid)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
