"""PPO with the PDiT trunk or SB3's networks: `python scripts/train_ppo.py --task atari/pong --out runs/pong`.

See generalist/integrations/ppo.py and docs/online_offline.md.
"""
import sys

from generalist.cli import main

if __name__ == "__main__":
    sys.exit(main(["ppo", *sys.argv[1:]]))  # user errors: one line, status 2
