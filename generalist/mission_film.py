"""The BabyAI view read through its mission (`PDiTConfig.mission_film`, beyond the paper).

Every BabyAI model of this project decides by search: shown another episode's mission it succeeds
about as often, and its first pickup is the mission's object at chance (docs/babyai.md, the
mission-reliance and pickup diagnostics). PDiT meets the words and the view only in the
perceiver's attention, where a word must find the cells it names through pooled plane tokens.
BabyAI's own baselines (Chevalier-Boisvert et al. 2019) read the view through the instruction
instead: FiLM (Perez et al. 2018) makes the mission a per-feature scale and shift of every cell's
features, so "red ball" can switch on the cells that hold one. Here:

    h_c     = relu(W1 (E_obj[o_c] + E_col[k_c] + E_state[s_c]))       each cell c of the 7x7 view
    m       = GRU(E_word[w_1 .. w_n])_n                                the mission, read in order
    g, b    = G m                                                      one scale and shift per feature
    f_c     = relu((1 + g) * W2 h_c + b)
    FiLM(o) = U [f_1 ; ... ; f_49]                                     added to the integration token

U's flat map keeps where the switched-on cells are (the direction to walk). The result joins
the integration token e_int, the token the decider reads at every layer, so it reaches the
decision on the path the observation already takes; it reads o^k alone, so perception stays
cacheable per timestep. `1 + g` starts the scale at one: at initialisation the features do not
depend on the mission and the mission learns to modulate them.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn


def cell_ids(obs: Mapping[str, Tensor]) -> Tensor:
    """The view's (object, colour, state) ids per cell, int64 [..., 49, 3], from either grid input:
    `cells` (the cell, one-hot and joint codings) or `planes` (float ids [..., 3, 49])."""
    if "cells" in obs:
        return obs["cells"].long()
    return obs["planes"].transpose(-1, -2).round().long()


class MissionFiLM(nn.Module):
    """FiLM(o) [..., Dp] for one BabyAI observation (see the module docstring for the maths)."""

    def __init__(self, grid_spec: Mapping[str, Any], width: int) -> None:
        super().__init__()
        channels = max(width // 4, 1)
        self.object = nn.Embedding(grid_spec["n_object"], width)
        self.color = nn.Embedding(grid_spec["n_color"], width)
        self.state = nn.Embedding(grid_spec["n_state"], width)
        self.cell_map = nn.Linear(width, width)  # W1
        self.feature_map = nn.Linear(width, channels)  # W2
        self.mission = nn.GRU(width, width, batch_first=True)
        self.modulation = nn.Linear(width, 2 * channels)  # G
        self.output = nn.Linear(grid_spec["plane_dim"] * channels, width)  # U

    def forward(self, cells: Tensor, words: Tensor, word_valid: Tensor) -> Tensor:
        """cells: int64 [..., 49, 3]; words: the embedded mission [..., M, Dp]; word_valid: bool
        [..., M], True on words (a mission's words come first, padding after)."""
        lead = cells.shape[:-2]
        cell = self.object(cells[..., 0]) + self.color(cells[..., 1]) + self.state(cells[..., 2])
        features = self.feature_map(torch.relu(self.cell_map(cell)))  # [..., 49, C]
        outputs, _ = self.mission(words.reshape(-1, *words.shape[-2:]))  # [R, M, Dp]
        n_words = word_valid.reshape(-1, word_valid.shape[-1]).sum(-1)
        last = outputs[torch.arange(outputs.shape[0], device=outputs.device), (n_words - 1).clamp(min=0)]
        mission = (last * (n_words > 0)[:, None]).view(*lead, -1)  # an empty mission reads as zeros
        scale, shift = self.modulation(mission).unsqueeze(-2).chunk(2, dim=-1)
        modulated = torch.relu((1 + scale) * features + shift)
        return self.output(modulated.flatten(-2))
