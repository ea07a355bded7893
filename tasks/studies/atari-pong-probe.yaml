name: atari-pong-probe
description: >
  Why no Atari model learns (issue 12, docs/generalist.md): Pong alone on the scripted expert's
  data, the generalist recipe cut to Pong. The expert plays NOOP on 90% of its steps and repeats
  its last action on 89%; every generalist model plays NOOP on every step. One change at a time:
  no action history to copy (K = 1, against the generalist study's 1,000-step `pdit-pong`),
  larger patches (4 of 42x42 pixels a frame), more steps, and the loss weighted to the steps
  where the action changes (`model.action_change_weight`, the keyframe remedy for copying; a
  K = 8 Pong step costs 1.8 s in fp32 here, 30 minutes per 1,000 steps). The
  harness, 10 episodes on the card's seeds (the card's count), first target, greedy, last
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
  pdit-k1-3000-steps: {overrides: [model.context_length=1, training.steps=3000], seeds: [0]}
  # the tokenization lever (fewer, larger tokens helped MuJoCo and BabyAI): 4 patches of 42x42 a frame
  pdit-k1-patch42-3000-steps: {overrides: [model.context_length=1, tokenizer.patch_size=42, training.steps=3000], seeds: [0]}
  # the steps lever on the cheapest network that must read the frame (no history): 12.5 passes over the training episodes
  pdit-k1-patch42-20000-steps: {overrides: [model.context_length=1, tokenizer.patch_size=42, training.steps=20000], seeds: [0]}
  # the keyframe weighting against the generalist study's `pdit-pong` (this row again, on the same data)
  pdit: {overrides: [training.steps=1000], seeds: [0]}
  pdit-change10: {overrides: [training.steps=1000, model.action_change_weight=10], seeds: [0]}
  # the steps lever on the first model that presses (its loss still falls at 1,000 steps)
  pdit-change10-3000-steps: {overrides: [training.steps=3000, model.action_change_weight=10], seeds: [0]}
  # the keyframe weighting with the cheap tokens (4 patches of 42x42 a frame), long enough to converge
  pdit-patch42-change10-3000-steps: {overrides: [tokenizer.patch_size=42, training.steps=3000, model.action_change_weight=10], seeds: [0]}
  # the steps lever on the cheap model that presses (its loss still falls at 3,000 steps): 12.5 passes over the training episodes
  pdit-patch42-change10-20000-steps: {overrides: [tokenizer.patch_size=42, training.steps=20000, model.action_change_weight=10], seeds: [0]}
