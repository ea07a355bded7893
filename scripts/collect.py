"""Collect an offline dataset: `python scripts/collect.py --task mujoco/hopper --quality medium`.

A thin entry point; the same program is `generalist collect` (generalist.data.collect.main).
"""
import sys

from generalist.cli import main

if __name__ == "__main__":
    sys.exit(main(["collect", *sys.argv[1:]]))  # user errors: one line, status 2
