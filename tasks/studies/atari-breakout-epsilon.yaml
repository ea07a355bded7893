name: atari-breakout-epsilon
description: >
  The missed-serve lever for Breakout (issue 12, docs/generalist.md): the scripted expert serves
  on the first step without a ball, so its data shows each pre-serve frame once, and a model that
  misses it meets frames no game of the data contains (the Breakout data lever's models keep or
  lose the serve by a seed's draw). Here the same expert plays epsilon-greedy with epsilon 0.05
  (PPO experts' usual evaluation noise): about one serve in 27 is missed and retried on the next
  step, and the paddle's recoveries from a random move are in the data too. The same size and
  seed as tasks/studies/atari-breakout-games.yaml and its keyframe-only 42x42 model, so the rows
  compare. The harness, 10 episodes on the card's seeds (the card's count), first target,
  greedy, last checkpoint. Needs its own GENERALIST_HOME (the expert dataset differs).
recipe: generalist
overrides: ["mixture={atari/breakout: 1.0}"]
data:
  - {task: atari/breakout, quality: expert, steps: 480000, epsilon: 0.05, seed: 0}
evaluation:
  tasks: [atari/breakout]
  episodes: 10
table: {kind: scores}
runs:
  pdit-patch42-change10-10000-steps: {overrides: [tokenizer.patch_size=42, training.steps=10000, model.action_change_weight=10], seeds: [0, 1]}
