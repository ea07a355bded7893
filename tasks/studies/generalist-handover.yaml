name: generalist-handover
description: >
  DAgger-style fine-tuning of the 3x generalist (`generalist-entries17-33000-steps`, the generalist
  study's run, trained here again if its model is absent): that model plays each BabyAI level for
  a random number of steps, minigrid's bot takes over and finishes (`handover` data,
  generalist.data.handover), and the model is fine-tuned on the same eleven-task mixture with the
  BabyAI datasets swapped for their handover data (MuJoCo `medium` and Atari `expert` data
  unchanged). The harness on the cards' seeds and first target, 20 episodes per task, greedy, last
  checkpoint, on BabyAI and MuJoCo (Atari's data does not change, and the base model plays it at
  random level: Breakout's harness alone takes about 28 minutes here). A second fine-tuning lever
  beside it: Walker2d, the one task below 90% of its reference, sampled three times as often (at
  lr 1e-3 and at 3e-4, and for 6,000 steps), and five times. A third: the observation shortcut
  added to the model.
recipe: generalist
data:
  - {task: babyai/goto-redball, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-local, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/pickup-loc, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/putnext-local, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-obj, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-seq, quality: expert, episodes: 3000, seed: 0}
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
  - {task: atari/pong, quality: expert, steps: 120000, seed: 0}
  - {task: atari/breakout, quality: expert, steps: 120000, seed: 0}
  # the model plays up to about twice the bot's mean episode length (16 at least)
  - {task: babyai/goto-redball, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps}
  - {task: babyai/goto-local, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps}
  - {task: babyai/pickup-loc, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps}
  - {task: babyai/putnext-local, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps, handover_steps: 32}
  - {task: babyai/goto-obj, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps}
  - {task: babyai/goto-seq, quality: handover, episodes: 3000, seed: 0, model_run: generalist-entries17-33000-steps, handover_steps: 64}
evaluation:
  tasks: [babyai/goto-redball, babyai/goto-local, babyai/pickup-loc, babyai/putnext-local, babyai/goto-obj, babyai/goto-seq, mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d]
  episodes: 20
runs:
  # the generalist study's 3x run, the model that plays the handover data (290 min here)
  generalist-entries17-33000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=33000], seeds: [0]}
  # 3,000 more steps from it, BabyAI on handover data
  handover-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, datasets.babyai=handover], seeds: [0, 1]}
  # the control: 3,000 more steps from it on the unchanged data
  expert-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model], seeds: [0, 1, 2]}
  # a second fine-tuning lever, for the task below 90% of its reference: Walker2d sampled 3x as often, unchanged data
  walker2d-weight3-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, reweight.mujoco/walker2d=3], seeds: [0, 1, 2]}
  # the same at a third of the learning rate: the fine-tunes at 1e-3 cost Hopper (59.4 at the start,
  # 44.4 and 40.4 after), so a gentler step may keep what the start model has while Walker2d gains
  walker2d-weight3-lr3e-4-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, optimizer.lr=3.0e-4, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, reweight.mujoco/walker2d=3], seeds: [0, 1, 2]}
  # the dose: Walker2d sampled five times as often (5/15 of the batches) at lr 1e-3
  walker2d-weight5-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, reweight.mujoco/walker2d=5], seeds: [0, 1, 2]}
  # the weight-3 lever for twice the steps: Walker2d gets about 1,400 more steps instead of 700
  walker2d-weight3-6000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=6000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, reweight.mujoco/walker2d=3], seeds: [0, 1]}
  # the weight-3 lever again, from the committed 3x run's model (the release until 2026-12-21, now
  # pretrained/generalist-small-33000-steps; its results name it by its old path) and on a second
  # collection: each seed falls below 0.9 of a reference on another task, but the average of seed
  # 0's weights with its start's is the release now (pretrained/generalist-small, docs/generalist.md)
  walker2d-weight3-release-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=pretrained/generalist-small-33000-steps, reweight.mujoco/walker2d=3], seeds: [0, 1]}
  # the weight-3 lever on the release's one undecided short task: GoToRedBall sampled 3x as often,
  # 3,000 steps from the release itself (pretrained/generalist-small), unchanged data; the plan and
  # the rule that could make one of them (or its average with the release) the release are in
  # docs/generalist.md, "The GoToRedBall lever on the release", written before they trained
  goto-redball-weight3-release-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=pretrained/generalist-small, reweight.babyai/goto-redball=3], seeds: [0, 1]}
  # the same at a third of the learning rate: every weight-3 fine-tune at 1e-3 (and its averages
  # with 0.6 to 0.8 of it) cost Hopper and Walker2d, so a gentler step may keep them
  goto-redball-weight3-release-lr3e-4-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, optimizer.lr=3.0e-4, training.init_from=pretrained/generalist-small, reweight.babyai/goto-redball=3], seeds: [0, 1]}
  # its control on the same collection: 3,000 steps from the release on the unchanged mixture
  expert-release-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=pretrained/generalist-small-33000-steps], seeds: [0]}
  # how the observation reaches the decider: the observation shortcut (beyond the paper; on
  # PutNextLocal alone it took `pdit` from 0.10 to 0.32 success, docs/babyai.md) added to the 3x
  # model, starting with no effect (its maps at zero), 3,000 steps on the unchanged data
  shortcut-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-handover/generalist-entries17-33000-steps-seed0/model, model.observation_shortcut=true], seeds: [0, 1]}
table: {kind: scores}
