"""Cost of the online GP's learning step and of one correction query, with 100 samples held
(the default window): ``python docs/history/scratch-session-19/online_update_cost.py``.

Fills a posterior with a constant offset the way ``tests/test_online_residual.py`` does, then
times ``OnlineRollResidual.update`` on a cycle that adds a datum, and ``correction`` for 1 and
5 queries (the state; the state and the plan's steps at H = 5)."""

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tests"))
import test_online_residual as t

from control.adaptation import OnlineRollResidual
from control.config import ControllerConfig
from control.residual import ResidualQuery, ZeroResidual

model = OnlineRollResidual(ZeroResidual(), ControllerConfig().learning, ControllerConfig().dt)
t.feed(model, lambda roll: 0.4, 400)
post = model.posterior
adds = replace(post, cycle=2 * 150 + 1)  # the next cycle is an even one: it adds a datum
assert model.update(adds, post.recent[-1]).samples == post.samples


def per_call_us(f, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - start) / n * 1e6


print(f"samples held {post.samples}")
print(f"update adding a datum: {per_call_us(lambda: model.update(adds, post.recent[-1]), 300):.0f} us")
for n in (1, 5):
    q = ResidualQuery(*(np.full(n, v) for v in (2.5, 0.0, 0.01, 0.0, 0.05, 2.5, 0.0)))
    print(f"correction, {n} queries: {per_call_us(lambda q=q: model.correction(q), 2000):.0f} us")
