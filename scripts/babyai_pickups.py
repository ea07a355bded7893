"""What a model picks up on a BabyAI level, and how its failed episodes end (generalist/evaluation/pickups.py)."""
import sys

from generalist.evaluation.pickups import main

if __name__ == "__main__":
    sys.exit(main())
