name: mujoco-medium-replay
description: >
  Goal 3's `medium-replay` half decided where `mujoco-pdit-dt` left it closest: HalfCheetah,
  where `pdit` led `dt` on each of three seeds (30.6 against 28.1) without separating. The same
  rows as that study's `-halfcheetah-medium-replay` pair (the generalist recipe cut to one body,
  the whole state as one token, 1,000 steps), on a buffer collected again (one uninterrupted SAC
  run; the same bytes on the AVX2 and on the AVX-512 bf16 EPYC), with ten seeds a variant and 100
  episodes a seed, so that `generalist compare --threshold 1` can decide. Precision `auto`: the
  committed results trained in bf16 on the AVX-512 bf16 EPYC (seeds 0 and 1 also in fp32 on the
  AVX2 EPYC, under results/mujoco-medium-replay/fp32-avx2/). The harness: the card's seeds, first
  target, greedy, last checkpoint.
recipe: generalist
overrides: [tokenizer.entries_per_patch=17, training.steps=1000]
data:
  - {task: mujoco/halfcheetah, quality: medium-replay, steps: 80000, train_steps: 300000, eval_every: 2000, seed: 0}
evaluation:
  tasks: [mujoco/halfcheetah]
  episodes: 100
table: {kind: scores}
runs:
  dt-halfcheetah-medium-replay: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", datasets.mujoco/halfcheetah=medium-replay, model.variant=dt], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-halfcheetah-medium-replay: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", datasets.mujoco/halfcheetah=medium-replay], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
