"""Sum the XLA compilations of a test-suite run by test module and by test.

    CASSIE_COMPILE_LOG=/tmp/compiles.tsv python -m pytest -q
    python scripts/compile_profile.py /tmp/compiles.tsv [--top 25]

The log (tests/conftest.py writes it) has one line per compilation: test id,
function name, seconds. Compilations in ``train.py`` subprocesses are not in
it (they show in ``pytest --durations`` instead).
"""

import argparse
import collections
import pathlib
import sys


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
  ap.add_argument("log", type=pathlib.Path)
  ap.add_argument("--top", type=int, default=25, help="how many tests and functions to list")
  args = ap.parse_args(argv)
  if not args.log.is_file():
    sys.exit(f"{args.log}: no such file (run the suite with CASSIE_COMPILE_LOG={args.log})")
  by_module, by_test, by_fun = collections.Counter(), collections.Counter(), collections.Counter()
  count = 0
  for line in args.log.read_text(encoding="utf-8").splitlines():
    try:
      test, fun, secs = line.split("\t")
      secs = float(secs)
    except ValueError:
      sys.exit(f"{args.log}: not a compile log line: {line!r}")
    count += 1
    by_module[test.split("::")[0]] += secs
    by_test[test] += secs
    by_fun[fun] += secs
  print(f"{count} compilations, {sum(by_module.values()):.0f} s in all (summed over workers)")
  for title, table, n in (("module", by_module, None), ("test", by_test, args.top),
                          ("function", by_fun, args.top)):
    print(f"\nby {title}:")
    for name, secs in table.most_common(n):
      print(f"  {secs:8.1f} s  {name}")


if __name__ == "__main__":
  main()
