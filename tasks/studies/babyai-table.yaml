name: babyai-table
description: >
  The paper's BabyAI table (RvS on bot data) at CPU scale (issue 15): one model per variant over
  the four-level mixture, identical data, steps and seeds; the harness's 100 episodes per level on
  the cards' seeds, target return 1, greedy, last checkpoint.
recipe: babyai-paper-cpu
data:
  - {task: babyai/goto-redball, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-local, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/pickup-loc, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/putnext-local, quality: expert, episodes: 3000, seed: 0}
evaluation:
  tasks: [babyai/goto-redball, babyai/goto-local, babyai/pickup-loc, babyai/putnext-local]
  episodes: 100
runs:
  pdit: {overrides: [model.variant=pdit], seeds: [0, 1, 2]}
  dt: {overrides: [model.variant=dt], seeds: [0, 1, 2]}
  gato: {overrides: [model.variant=gato], seeds: [0, 1, 2]}
  vanilla: {overrides: [model.variant=vanilla], seeds: [0, 1, 2]}
  no_dense: {overrides: [model.variant=no_dense], seeds: [0, 1, 2]}
  no_perceiver: {overrides: [model.variant=no_perceiver], seeds: [0]}  # on BabyAI the same network as dt (its 3 seeds)
  no_decider: {overrides: [model.variant=no_decider], seeds: [0, 1, 2]}
  # the steps lever (docs/babyai.md): the same recipe trained four times as long
  pdit-8000-steps: {overrides: [model.variant=pdit, training.steps=8000], seeds: [0]}
  dt-8000-steps: {overrides: [model.variant=dt, training.steps=8000], seeds: [0]}
