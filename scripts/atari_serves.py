"""When a Breakout model serves after a lost life, and whether it stalls (generalist/evaluation/serves.py)."""
import sys

from generalist.evaluation.serves import main

if __name__ == "__main__":
    sys.exit(main())
