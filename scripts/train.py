"""Train one PDiT over a mixture of tasks: `python scripts/train.py --recipe quickstart`.

Also runs under `accelerate launch` and `torchrun`; see generalist/training.py.
"""
import sys

from generalist.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))  # user errors: one line, status 2
