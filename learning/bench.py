"""Time the fast predictor on a model file, one BLAS thread, and measure the error of the
approximate variances against the exact one::

    python -m learning.bench MODEL.npz [--modes exact,lowrank,subset,sparse] [--inducing M] [--queries 2000] [--json]

Per mode: median wall time of one query (three outputs) for the mean, mean + latent
variance, and mean + variance + d mean / d xi, and a horizon batch per point
(``learning.predictor.benchmark_predictor``); for the approximate modes the variance error
against the exact one on the same queries (``learning.predictor.variance_error``; worst
output; queries are training inputs perturbed by 0.1 standard deviation), and the mean's
error in prior standard deviations (only ``sparse``, the FITC posterior of
``learning.sparse``, has a mean that is not the exact one).
"""

from __future__ import annotations

import argparse
import json
import sys

from learning.io import LearningFileError, load_model
from learning.predictor import benchmark_predictor
from learning.sparse import DEFAULT_INDUCING, make_predictor


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m learning.bench", description=__doc__.split("\n")[0]
    )
    ap.add_argument("model")
    ap.add_argument("--modes", default="exact,lowrank,subset,sparse")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--inducing", type=int, default=DEFAULT_INDUCING, help="inducing points per output of the sparse mode")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        model = load_model(args.model)
    except LearningFileError as exc:
        print(f"bench: error: {exc}", file=sys.stderr)
        return 2
    results = {}
    for mode in args.modes.split(","):
        pred = make_predictor(model, mode, args.inducing)
        r = benchmark_predictor(pred, n_queries=args.queries)
        r["rank_or_subset"] = [int(v) for v in pred.lowrank_rank]  # type: ignore[assignment]
        results[mode] = r
        line = (
            f"{mode:8s} N = {model.n_train}: mean {r['mean_us']:.0f} us, mean+var "
            f"{r['mean_var_us']:.0f} us, mean+var+grad {r['mean_var_grad_us']:.0f} us, "
            f"batch of {int(r['horizon'])} {r['batch_mean_var_per_point_us']:.0f} us/point ({r['batch_mean_var_us']:.0f} us); "
            f"rank/subset {[int(v) for v in pred.lowrank_rank]}"
        )
        if mode != "exact":
            line += (
                f"; var error / prior max {r['var_err_prior_max']:.2e} median "
                f"{r['var_err_prior_p50']:.2e}, std rel. err. p95 {r['std_rel_err_p95']:.2f} "
                f"(with noise: {r['std_obs_rel_err_p95']:.3f}), below exact "
                f"{100 * r['var_underestimate_frac']:.1f} %; mean error / prior std max "
                f"{r['mean_err_prior_max']:.2e} median {r['mean_err_prior_p50']:.2e}"
            )
        print(line)
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
