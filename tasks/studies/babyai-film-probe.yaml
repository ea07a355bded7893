name: babyai-film-probe
description: >
  Does the mission-modulated view make `pdit` read BabyAI's missions (issue 12, docs/babyai.md)?
  Every BabyAI model so far succeeds about as often when shown another episode's mission: its
  successes are search. `model.mission_film` (beyond the paper) adds to each observation's
  integration token the view's cells scaled and shifted by the mission (FiLM, as BabyAI's own
  baselines read the view). On GoToLocal (one room, the mission names one of up to eight objects)
  and PutNextLocal (two objects and a relation), each alone, 12000 bot episodes a level (10% held
  out for the mission-reliance tool), the binding probe's recipe: `small`, channel planes, K = 8,
  batch 64, lr 1e-3, 3000 steps; `pdit` with and without FiLM, two seeds; success over the
  harness's 100 episodes (the cards' seeds, target return 1, greedy, last checkpoint).
recipe: babyai-putnext-probe
overrides: [optimizer.lr=1.0e-3, training.steps=3000, checkpoint.every=1000, tokenizer.grid_mode=plane, heldout_fraction=0.1]
data:
  - {task: babyai/goto-local, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/putnext-local, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/goto-local, quality: contrast, episodes: 12000, seed: 0}
evaluation:
  tasks: [babyai/goto-local, babyai/putnext-local]
  episodes: 100
runs:
  pdit-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}"], seeds: [0, 1]}
  pdit-film-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", model.mission_film=true], seeds: [0, 1]}
  # without the return-to-go: BabyAI's return is 1 - 0.9 T / max_steps on success, so the
  # return-to-go with the timestep tells a model how many steps remain, and the view then tells it
  # which object is that far without the mission (and at evaluation, target 1 says none remain)
  pdit-obs-act-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", model.layout=obs-act], seeds: [0, 1]}
  pdit-film-obs-act-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", model.layout=obs-act, model.mission_film=true], seeds: [0, 1]}
  # mission-contrast data: 6000 layouts twice each, once with the level's mission and once with one
  # naming other objects of the room (generalist.data.contrast), so the first view is the same and
  # only the mission tells the two paths apart; 12000 rows as the expert data
  pdit-contrast-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=contrast], seeds: [0, 1]}
  pdit-film-contrast-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", datasets.babyai=contrast, model.mission_film=true], seeds: [0, 1]}
  pdit-putnext-local: {overrides: ["mixture={babyai/putnext-local: 1.0}"], seeds: [0, 1]}
  pdit-film-putnext-local: {overrides: ["mixture={babyai/putnext-local: 1.0}", model.mission_film=true], seeds: [0, 1]}
