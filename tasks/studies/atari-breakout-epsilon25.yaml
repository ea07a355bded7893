name: atari-breakout-epsilon25
description: >
  The early-lost-life lever for Breakout (issue 12, docs/generalist.md). The serve diagnostic
  (scripts/atari_serves.py) measured where the models stall: they serve at the start of every
  game, then lose a life within about 50 to 230 steps and choose FIRE on almost no step without
  a ball for thousands of steps. On the card's seeds the noiseless expert first loses a life
  after 570 to 1,723 steps, so its data hardly shows a lost life that early, the wall still whole. Here the
  same expert plays epsilon-greedy with epsilon 0.25 (its policy card's `eval_mixed` setting:
  70.1 a game against 381.1): lives are lost early and often, about one serve in five is missed
  and retried, and uniform noise keeps the expert's action the most likely one at every step,
  so a greedy model still imitates the expert. The same size and seed as
  tasks/studies/atari-breakout-games.yaml, and the 42x42 model unweighted: the keyframe weight
  would weigh every random move 10 times (the probe found the weighting level with none, two
  seeds each, tasks/studies/atari-breakout-probe.yaml). The harness, 10 episodes on the card's seeds (the card's count), first target, greedy, last
  checkpoint. Needs its own GENERALIST_HOME (the expert dataset differs).
recipe: generalist
overrides: ["mixture={atari/breakout: 1.0}"]
data:
  - {task: atari/breakout, quality: expert, steps: 480000, epsilon: 0.25, seed: 0}
evaluation:
  tasks: [atari/breakout]
  episodes: 10
table: {kind: scores}
runs:
  pdit-patch42-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000], seeds: [0, 1]}
