"""How the pytest-xdist workers shared a test-suite run, module by module.

    CASSIE_TEST_TIMELINE=/tmp/timeline.tsv python -m pytest -q
    python scripts/test_timeline.py /tmp/timeline.tsv

The log (tests/conftest.py writes it) has one line per test: worker, test
id, start and end (epoch seconds). Prints, per worker, its modules in the
order they ran with their wall time, the worker's busy time and when it
finished, so that a worker that waits at the end shows.
"""

import argparse
import collections
import pathlib
import sys


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
  ap.add_argument("log", type=pathlib.Path)
  args = ap.parse_args(argv)
  if not args.log.is_file():
    sys.exit(f"{args.log}: no such file (run the suite with CASSIE_TEST_TIMELINE={args.log})")
  rows = []
  for line in args.log.read_text(encoding="utf-8").splitlines():
    try:
      worker, test, start, end = line.split("\t")
      rows.append((worker, test.split("::")[0], float(start), float(end)))
    except ValueError:
      sys.exit(f"{args.log}: not a timeline line: {line!r}")
  if not rows:
    sys.exit(f"{args.log}: empty")
  t0 = min(r[2] for r in rows)
  by_worker = collections.defaultdict(list)
  for r in rows:
    by_worker[r[0]].append(r)
  for worker in sorted(by_worker):
    runs = sorted(by_worker[worker], key=lambda r: r[2])
    print(f"{worker}: busy {sum(r[3] - r[2] for r in runs):.0f} s, done at {max(r[3] for r in runs) - t0:.0f} s")
    spans = []  # consecutive tests of one module
    for _, module, start, end in runs:
      if spans and spans[-1][0] == module:
        spans[-1][2] = end
      else:
        spans.append([module, start, end])
    for module, start, end in spans:
      print(f"  {start - t0:6.0f} -> {end - t0:6.0f} s  {end - start:6.0f} s  {module}")


if __name__ == "__main__":
  main()
