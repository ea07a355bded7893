"""Mission-contrast data (generalist.data.contrast): every layout twice, two missions, in the
real BabyAI levels with minigrid's bot."""
from __future__ import annotations

import numpy as np
import pytest

from generalist.data import collect as collectors
from generalist.data import contrast, load_card, load_episodes
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.tasks import get_task

OBJECT_IDS = {"ball": 6, "box": 7, "key": 5}  # minigrid's OBJECT_TO_IDX
COLOR_IDS = {"red": 0, "green": 1, "blue": 2, "purple": 3, "yellow": 4, "grey": 5}


def _room_objects(task: str, seed: int) -> set[tuple[str, str]]:
    env = make_env(task)
    env.reset(seed=seed)
    return {(o.type, o.color) for o in env.unwrapped.grid.grid if o is not None and o.type in contrast.TARGET_TYPES}


@pytest.mark.parametrize("task", ["babyai/goto-local", "babyai/putnext-local"])
def test_a_pair_is_one_layout_with_two_missions_the_bot_solves(data_home, task):
    """Each pair starts from the same view, with the level's own mission first (the `expert`
    collection's episode for that seed, action for action) and then one naming other objects of
    the same room, which the bot also solves."""
    collectors.collect(task, "contrast", episodes=6, seed=1)
    collectors.collect(task, "expert", episodes=3, seed=1)
    pairs, expert = load_episodes(task, "contrast"), load_episodes(task, "expert")
    card = load_card(task, "contrast")
    assert card["source"]["pairs"] == 3 and card["source"]["attempts"] == 3 + sum(card["source"]["skipped"].values())
    for i in range(3):
        own, other = pairs.episode(2 * i), pairs.episode(2 * i + 1)
        bot = expert.episode(i)
        assert own["seed"] == bot["seed"] and own["mission"] == bot["mission"]
        np.testing.assert_array_equal(own["actions"], bot["actions"])
        assert other["seed"] == -1 and other["mission"] != own["mission"]
        np.testing.assert_array_equal(other["image"][0], own["image"][0])
        assert other["direction"][0] == own["direction"][0]
        assert other["terminated"] and other["rewards"][-1] > 0
        room = _room_objects(task, int(own["seed"]))
        named = [(kind, color) for color in COLOR_IDS for kind in OBJECT_IDS if f"{color} {kind}" in other["mission"]]
        assert named and set(named) <= room


def test_contrast_collection_is_reproducible(data_home):
    collectors.collect("babyai/goto-local", "contrast", episodes=4, seed=3)
    first = [list(a) for a in load_episodes("babyai/goto-local", "contrast").dataset["actions"]]
    collectors.collect("babyai/goto-local", "contrast", episodes=4, seed=3)
    assert [list(a) for a in load_episodes("babyai/goto-local", "contrast").dataset["actions"]] == first


def test_contrast_refuses_what_it_cannot_make(data_home):
    with pytest.raises(InvalidValueError, match="episodes must be even, got 3"):
        collectors.collect("babyai/goto-local", "contrast", episodes=3)
    with pytest.raises(InvalidValueError, match="sized in episodes"):
        collectors.collect("babyai/goto-local", "contrast", steps=100)
    with pytest.raises(InvalidValueError, match="retargets GoTo, Pickup and PutNext instructions; this level's is"):
        collectors.collect("babyai/goto-seq", "contrast", episodes=2)
    with pytest.raises(InvalidValueError, match="unknown quality 'contrast'"):
        collectors.collect("mujoco/hopper", "contrast", episodes=2)
    with pytest.raises(InvalidValueError, match="needs minigrid's bot"):
        list(contrast.contrast_episodes(get_task("mujoco/hopper"), 1, 0, contrast.ContrastCounts()))
