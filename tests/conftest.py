import os

# Offscreen rendering for highway-env's pygame renderer and a non-interactive matplotlib.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
