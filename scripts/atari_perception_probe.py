"""Whether a Breakout model's perception encodes that a ball is in play (generalist/evaluation/perception_probe.py)."""
import sys

from generalist.evaluation.perception_probe import main

if __name__ == "__main__":
    sys.exit(main())
