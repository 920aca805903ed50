"""TeNet: a sentence in, a compact robot policy out (and, through tenet.codegen, a C header).

Importing the package registers the locomotion envs with Gymnasium ("tenet/AntDir-v0", ...).
"""

from tenet.suites.locomotion import register_envs

register_envs()
