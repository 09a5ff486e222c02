"""Times the authors' PyTorch IRAT (``MDrW/ICML2022-IRAT``, commit 6d8cfd4) for the README's
ratio, without changing their code: it wraps three methods of their ``MPERunner``
(``warmup``, ``train``, ``eval``) with timestamps and then runs their own
``train/train_mpe_trsyn.py`` unchanged, with the arguments given here.

The timed span runs from the end of ``warmup()`` (start-up, env creation and the first reset
are done) to the end of the last ``train()`` call, less the first evaluation (their two
``eval()`` calls at episode 0). Rollouts, updates, their per-update model save, logging and
later evaluations stay in. It prints ``authors env-steps/s: X`` = updates x episode_length x
n_rollout_threads / that span.

    IRAT_AUTHORS_SRC=/path/to/checkout CUDA_VISIBLE_DEVICES="" \\
        python benchmarks/authors_timing.py <their script's flags> --num_env_steps 20000 ...

``benchmarks/README.md`` lists the flags and the environment. This file imports their
package, so it runs only in a virtual environment that has it (PyTorch, gym 0.24); it is not
part of irat-jax and no test imports it.
"""

import os
import runpy
import sys
import time

SRC = os.environ.get("IRAT_AUTHORS_SRC")
if not SRC:
    sys.exit("authors_timing.py: set IRAT_AUTHORS_SRC to the checkout of MDrW/ICML2022-IRAT "
             "(with a symlink onpolicy -> irat_code)")
sys.path.insert(0, SRC)

from onpolicy.runner.shared import mpe_runner_trsyn  # noqa: E402

Runner = mpe_runner_trsyn.MPERunner
marks = {"start": None, "updates": [], "evals": []}  # evals: (episode, seconds)


def _wrap(name, after):
    original = getattr(Runner, name)

    def wrapped(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = original(self, *args, **kwargs)
        after(self, t0, time.perf_counter())
        return out

    setattr(Runner, name, wrapped)


def _after_warmup(runner, t0, t1):
    marks["steps_per_update"] = runner.episode_length * runner.n_rollout_threads
    marks["start"] = t1


_wrap("warmup", _after_warmup)
_wrap("train", lambda runner, t0, t1: marks["updates"].append(t1))
# their loop evaluates after the episode's update, so episode = updates done - 1
_wrap("eval", lambda runner, t0, t1: marks["evals"].append((len(marks["updates"]) - 1, t1 - t0)))

script = os.path.join(SRC, "irat_code", "scripts", "train", "train_mpe_trsyn.py")
os.chdir(os.path.join(SRC, "irat_code", "scripts"))  # their sys.path line is relative to it
sys.argv = [script] + sys.argv[1:]
runpy.run_path(script, run_name="__main__")

n = len(marks["updates"])
first_eval = sum(s for episode, s in marks["evals"] if episode == 0)
span = marks["updates"][-1] - marks["start"] - first_eval
steps = n * marks["steps_per_update"]
print(f"[timing] updates {n}, env-steps {steps}, timed {span:.2f} s "
      f"(first evaluation {first_eval:.2f} s left out)")
print(f"authors env-steps/s: {steps / span:.1f}")
