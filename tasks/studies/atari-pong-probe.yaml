name: atari-pong-probe
description: >
  Why no Atari model learns (issue 12, docs/generalist.md): Pong alone on the scripted expert's
  data, the generalist recipe cut to Pong. The expert repeats its last action on 96% of the
  steps and plays NOOP on 90% of them, and the generalist's models play NOOP on every step
  (the offline metrics' copycat check: accuracy 0.96 with 0.34 where the action changes). One
  change at a time against the 1,000-step `pdit` (the generalist study's `pdit-pong` again, on the
  same data): no action history to copy (K = 1), the loss weighted to the steps where the
  action changes (`model.action_change_weight`, the keyframe remedy), and more steps.
  The harness, 10 episodes on the card's seeds (the card's count), first target, greedy, last
  checkpoint.
recipe: generalist
overrides: ["mixture={atari/pong: 1.0}"]
data:
  - {task: atari/pong, quality: expert, steps: 120000, seed: 0}
evaluation:
  tasks: [atari/pong]
  episodes: 10
table: {kind: scores}
runs:
  pdit: {overrides: [training.steps=1000], seeds: [0]}
  pdit-k1-3000-steps: {overrides: [model.context_length=1, training.steps=3000], seeds: [0]}
  pdit-change10: {overrides: [training.steps=1000, model.action_change_weight=10], seeds: [0]}
  pdit-4000-steps: {overrides: [training.steps=4000], seeds: [0]}
