name: atari-breakout-games
description: >
  The data lever for Breakout (issue 12, docs/generalist.md): on the Breakout probe's 53 games
  the weighted 42x42-patch model scores 9.8 after 10,000 steps and no more after 20,000 (8.2),
  where its loss has fallen from 0.22 to 0.12: more steps fit the training games better and play
  no better. Here the same expert (seed 0) gives four times the steps, and the probe's best model
  (4 patches of 42x42 pixels a frame, the steps where the action changes weighing 10) trains the
  same 10,000 steps. The harness, 10 episodes on the card's seeds (the card's count), first
  target, greedy, last checkpoint. Needs its own GENERALIST_HOME beside the probe's (the Breakout
  dataset has another size).
recipe: generalist
overrides: ["mixture={atari/breakout: 1.0}"]
data:
  - {task: atari/breakout, quality: expert, steps: 480000, seed: 0}
evaluation:
  tasks: [atari/breakout]
  episodes: 10
table: {kind: scores}
runs:
  pdit-patch42-change10-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000, model.action_change_weight=10], seeds: [0, 1]}
  # with four times the data, do twice the steps still fit the games better and play no better?
  pdit-patch42-change10-20000-steps: {overrides: [tokenizer.patch_size=42, training.steps=20000, model.action_change_weight=10], seeds: [0]}
  # the serve is about 1 step in 450: each step also weighs (its action's count in the batch) ** -0.5
  pdit-patch42-change10-balance05-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000, model.action_change_weight=10, model.action_balance=0.5], seeds: [0, 1]}
  # the play lever (a ball earns these models 0.9-3.1 points, the expert 76; scripts/atari_serves.py):
  # 12x12 patches, 49 tokens a frame against 4, the paper's default; 2.9 times the step cost here
  pdit-change10-10000-steps: {overrides: [tokenizer.patch_size=12, training.steps=10000, model.action_change_weight=10], seeds: [0]}
