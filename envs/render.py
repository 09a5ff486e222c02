"""GIFs of episodes: any environment with a ``draw(ax, state, params)`` method.

    frames = envs.render.frames(env, params, states)   # states: a batched-over-time pytree
    envs.render.write_gif(path, frames, fps=10)
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np


def frames(env, params, states, title=None, size=4.0) -> list[np.ndarray]:
    """RGB frames ``[H, W, 3]`` of ``states`` (leaves with a leading time axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = jax.device_get(states)
    n = jax.tree.leaves(states)[0].shape[0]
    out = []
    for t in range(n):
        fig, ax = plt.subplots(figsize=(size, size), dpi=80)
        env.draw(ax, jax.tree.map(lambda x, t=t: x[t], states), params)
        ax.set_title(f"{title + '  ' if title else ''}step {t}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return out


def write_gif(path, images, fps=10):
    """Write ``images`` as a looping GIF, atomically (a temporary file, then a rename)."""
    import imageio.v2 as imageio

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.gif")
    imageio.mimsave(tmp, images, duration=1.0 / fps, loop=0)
    os.replace(tmp, path)
    return path
