"""The paper's baselines, trained on our datasets and scored by our evaluation protocol.

dt.py           Decision Transformer (Chen et al. 2021), sizes S / M / L and their parameter counts
prompt_dt.py    Prompt-DT (Xu et al. 2022): a few expert steps of the task as a prompt
prompt_dt_hn.py Prompt-DT-HN: the prompt encoded and fed to TeNet's hypernetwork, which generates
                the policy MLP
data.py         demos as episodes with returns-to-go (rewards from the Minari dataset), windows, prompts
models.py       method name -> config and model; checkpoint.py: safetensors + JSON, never unpickled
options.py      the command-line options (light: no torch); train.py, evaluate.py: `tenet-baseline`

This package's own import stays light (no torch): the command line checks its arguments first.
"""

METHODS = ("dt", "prompt-dt", "prompt-dt-hn")
SIZE_NAMES = ("s", "m", "l")
PROMPT_MODES = ("last", "random")  # which steps of a demonstration make a prompt (prompt_dt.py)
