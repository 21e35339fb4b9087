import os

# MuJoCo picks its GL backend at import time; headless machines need EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

# The template is a folder to copy, not an installed plugin.
collect_ignore_glob = ["plugins/_template/*"]
