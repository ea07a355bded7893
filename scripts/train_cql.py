"""Offline CQL with a PDiT (or MLP) actor: `python scripts/train_cql.py --task mujoco/hopper --quality medium --out runs/cql`.

See generalist/integrations/cql.py and docs/online_offline.md.
"""
import sys

from generalist.cli import main

if __name__ == "__main__":
    sys.exit(main(["cql", *sys.argv[1:]]))  # user errors: one line, status 2
