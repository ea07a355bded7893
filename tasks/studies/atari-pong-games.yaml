name: atari-pong-games
description: >
  The data lever for Pong (issue 12, docs/generalist.md): the Pong probe's models with the
  keyframe weighting press at the wrong times after 8 training games; here the same expert
  (seed 0) gives four times the steps (34 games) and the probe's cheapest pressing model,
  4 patches of 42x42 pixels a frame with the steps where the action changes weighing 10, trains
  the same number of steps. The harness, 10 episodes on the card's seeds (the card's count),
  first target, greedy, last checkpoint. Needs its own GENERALIST_HOME beside the probe's (the
  Pong dataset has another size).
recipe: generalist
overrides: ["mixture={atari/pong: 1.0}"]
data:
  - {task: atari/pong, quality: expert, steps: 480000, seed: 0}
evaluation:
  tasks: [atari/pong]
  episodes: 10
table: {kind: scores}
runs:
  pdit-patch42-change10-3000-steps: {overrides: [tokenizer.patch_size=42, training.steps=3000, model.action_change_weight=10], seeds: [0]}
  pdit-patch42-change10-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000, model.action_change_weight=10], seeds: [0]}
