name: babyai-counterfactual
description: >
  Do counterfactual-mission windows make `pdit` read BabyAI's missions (issue 12, docs/babyai.md)?
  Every GoToLocal model so far succeeds about as often when shown another episode's mission, and
  its teacher-forced accuracy hardly drops: the history of the bot's actions already tells where it
  is going. Here the bot's 12000 GoToLocal episodes carry, at every step, the bot's action there for
  another mission of the layout (`counterfactual` data, generalist.data.counterfactual, BabyAI's
  DAgger oracle), and half the training windows (`counterfactual_fractions`) show that mission and
  are trained on those actions, so the history points at the wrong object and only the mission
  tells the right step. Beside it: the control without such windows, `dt`, no return-to-go, three
  times the steps, one token per view cell, every window counterfactual, and FiLM. Everything else is
  the film probe's plain `pdit-goto-local` (the same episodes but one layout): `small`, channel
  planes, K = 8, batch 64, lr 1e-3, 3000 steps, 10% held out; success over the harness's 100
  episodes (the cards' seeds, target return 1, greedy, last checkpoint).
recipe: babyai-putnext-probe
overrides: [optimizer.lr=1.0e-3, training.steps=3000, checkpoint.every=1000, tokenizer.grid_mode=plane, heldout_fraction=0.1]
data:
  - {task: babyai/goto-local, quality: counterfactual, episodes: 12000, seed: 0}
evaluation:
  tasks: [babyai/goto-local]
  episodes: 100
runs:
  # the control: the same data and recipe, no counterfactual window (the film probe's
  # `pdit-goto-local` on the same layouts but one); the reliance tool's counterfactual accuracy
  # needs a model of its own to read these episodes
  pdit-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual], seeds: [0]}
  pdit-counterfactual-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}"], seeds: [0, 1]}
  # `dt` read a little more of the mission than `pdit` in the scale study
  dt-counterfactual-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}", model.variant=dt], seeds: [0]}
  # without the return-to-go: in a counterfactual window it is the own episode's, so with the
  # timestep it still says how far the own mission's object is (the film probe's obs-act leak)
  pdit-counterfactual-obs-act-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}", model.layout=obs-act], seeds: [0]}
  # three times the steps (the loss was still falling at 3000)
  pdit-counterfactual-goto-local-9000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}", training.steps=9000, checkpoint.every=3000], seeds: [0]}
  # one token per view cell (the paper's text), so a word can attend to the cell it names: the
  # plane coding must bind an object's type and colour across two tokens (the binding probe)
  pdit-counterfactual-cell-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}", tokenizer.grid_mode=cell], seeds: [0]}
  # every window counterfactual: the history never agrees with the mission shown
  pdit-counterfactual-all-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 1.0}"], seeds: [0]}
  # the mission's own path to the view (FiLM, beyond the paper): in the film probe it reached the
  # view and the decision did not use it; here half the windows need it
  pdit-film-counterfactual-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=counterfactual, "counterfactual_fractions={babyai/goto-local: 0.5}", model.mission_film=true], seeds: [0]}
