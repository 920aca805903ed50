"""TeNet: a sentence in, a compact robot policy out (and, through tenet.codegen, a C header).

Importing the package registers the locomotion envs with Gymnasium ("tenet/AntDir-v0", ...) and
"tenet/SuiteTask-v0" (one task of any suite, what the datasets' env specs name).
"""

from tenet.suites.locomotion import register_envs
from tenet.suites.registry import register_task_env

register_envs()
register_task_env()
