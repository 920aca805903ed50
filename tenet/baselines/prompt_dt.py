"""Prompt-DT (Xu et al. 2022): a Decision Transformer told the task by a few expert steps of it.

The prompt is `prompt_steps` steps of each of `prompt_episodes` expert episodes of the task
(Prompt-DT's default 5 x 1), as (return-to-go, state, action, timestep) tokens with embeddings of
their own (Prompt-DT's `prompt_embed_*`), placed before the DT context of the last K = 20 steps;
the same causal backbone reads both and the actions are read off the context's state tokens.

Which steps: Prompt-DT's default (`stochastic_prompt` off) takes the last steps of the prompt
episode; "random" takes a random segment of it. In training each sampled context of task k gets
the prompt of a random training demonstration of task k; at evaluation the prompt comes from the
task's training-seed demonstrations (the checkpoint's prompt bank, data.py), never from the
episode being evaluated. Sizes and parameter counts: dt.py.
"""

from __future__ import annotations

from torch import Tensor

from tenet.baselines.dt import DecisionTransformer, DTConfig, Prompt, StepEmbedding
from tenet.errors import TenetError

PROMPT_STEPS = 5  # Prompt-DT's default prompt length K* (per episode)
PROMPT_EPISODES = 1  # Prompt-DT's default number of prompt episodes


class PromptDecisionTransformer(DecisionTransformer):
    """DT with a prompt prefix embedded by its own StepEmbedding."""

    def __init__(self, cfg: DTConfig):
        if cfg.prompt_len == 0:
            raise TenetError("Prompt-DT needs prompt_steps and prompt_episodes > 0")
        super().__init__(cfg)
        self.prompt_embed = StepEmbedding(cfg.obs_dim, cfg.act_dim, cfg.max_ep_len, cfg.n_embd)

    def prompt_tokens(self, prompt: Prompt | None, batch: int) -> tuple[Tensor, Tensor]:
        """prompt (B, P, .) -> tokens (B, 3P, n_embd) and their validity (B, 3P)."""
        if prompt is None:
            raise TenetError("Prompt-DT needs a prompt")
        if prompt.obs.shape[:2] != (batch, self.cfg.prompt_len):
            raise TenetError(f"prompt of shape {tuple(prompt.obs.shape[:2])}, expected "
                             f"({batch}, {self.cfg.prompt_len})")
        tokens = self.prompt_embed(prompt.rtg, prompt.obs, prompt.act, prompt.timesteps)
        return tokens, prompt.mask.repeat_interleave(3, dim=1)
