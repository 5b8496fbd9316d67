"""Stand-in for the comparison command: writes OUT/table.md listing the directories given."""

import argparse
import pathlib
import sys


def main(argv=None) -> int:
  """`compare.py RUN_OR_PROGRAM_DIR ... --out DIR`: DIR/table.md names every directory."""
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument("dirs", nargs="+", metavar="RUN_OR_PROGRAM_DIR")
  p.add_argument("--out", required=True, metavar="DIR")
  args = p.parse_args(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  (out / "table.md").write_text("".join(f"- {d}\n" for d in args.dirs))
  return 0


if __name__ == "__main__":
  sys.exit(main())
