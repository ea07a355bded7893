name: atari-breakout-probe
description: >
  Why no Breakout model scores (issue 12, docs/generalist.md): Breakout alone on the scripted
  expert's data, the generalist recipe cut to Breakout. The generalist study's models never
  press FIRE, so the ball is never served and every game runs to the card's 27,000-step limit.
  The lever is the one that made the first Pong model press (tasks/studies/atari-pong-probe.yaml):
  the loss weighted to the steps where the action changes (`model.action_change_weight`), with
  the generalist's 12x12 patches and with 4 of 42x42 pixels a frame. The generalist study's
  1,000-step `pdit-breakout` (the same collection) is the unweighted row. The harness, 10 episodes
  on the card's seeds (the card's count), first target, greedy, last checkpoint.
recipe: generalist
overrides: ["mixture={atari/breakout: 1.0}"]
data:
  - {task: atari/breakout, quality: expert, steps: 120000, seed: 0}
evaluation:
  tasks: [atari/breakout]
  episodes: 10
table: {kind: scores}
runs:
  pdit-change10: {overrides: [training.steps=1000, model.action_change_weight=10], seeds: [0]}
  pdit-patch42-change10-3000-steps: {overrides: [tokenizer.patch_size=42, training.steps=3000, model.action_change_weight=10], seeds: [0]}
  # the steps lever on the cheap model (its loss still falls at 3,000 steps)
  pdit-patch42-change10-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000, model.action_change_weight=10], seeds: [0, 1]}
  pdit-patch42-change10-20000-steps: {overrides: [tokenizer.patch_size=42, training.steps=20000, model.action_change_weight=10], seeds: [0]}
  # the control: the same network and steps, unweighted (a second seed of each: one seed's
  # intervals overlap)
  pdit-patch42-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000], seeds: [0, 1]}
