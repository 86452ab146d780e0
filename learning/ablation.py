"""Ablation of the residual GP: feature set x nominal model x training-set size.

Every row fits one GP per output on the first N usable samples of TRAIN (a random subset,
``GPConfig.seed``) and scores it on all usable samples of TEST (another seed, so other
randomised twins), both re-targeted to the row's nominal model from their raw columns::

    python -m learning.ablation --train TRAIN.npz --test TEST.npz --out DIR
        [--features causal,paper] [--nominals simplified,extended] [--sizes 250,1000,3000]
        [--skip paper:extended:3000,...]

Columns: roll_dd / x_dd / y_dd rmse of the nominal model and of nominal + GP, the cut
1 - rmse_gp / rmse_nominal, 2-sigma coverage (observation variance), NLL, fit time (three
outputs, one BLAS thread) and the median time of one query (three outputs, mean + latent
variance, one BLAS thread; exact and ``subset`` variance, ``learning.predictor``).
Writes DIR/ablation.md (rewritten after each row, so a long run leaves partial results)
and DIR/ablation.json. The data files come from ``skistunt collect``; this module reads
arrays only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from learning.dataset import ResidualDataset
from learning.gp import GPConfig, evaluate, fit_dataset
from learning.io import LearningFileError, load_dataset
from learning.predictor import ResidualPredictor, benchmark_predictor
from learning.residuals import TARGET_NAMES


@dataclass(frozen=True)
class AblationRow:
    features: str
    nominal: str
    n_train: int
    fit_time_s: float
    predict_exact_us: float
    predict_subset_us: float
    rmse_nominal: tuple[float, float, float]
    rmse_gp: tuple[float, float, float]
    coverage_2sigma: tuple[float, float, float]
    nll: tuple[float, float, float]

    def cut(self, o: int) -> float:
        return 1.0 - self.rmse_gp[o] / self.rmse_nominal[o]


def _retarget(ds: ResidualDataset, features: str, nominal: str) -> ResidualDataset:
    out = ds.with_nominal(nominal) if nominal != ds.nominal_variant else ds  # type: ignore[arg-type]
    return out.with_feature_set(features) if features != out.feature_set.name else out


def run_row(
    train: ResidualDataset, test: ResidualDataset, features: str, nominal: str, n: int,
    seed: int = 0,
) -> AblationRow:  # fmt: skip
    """Fit and score one configuration (see the module docstring)."""
    tr = _retarget(train, features, nominal).without_training_wheel()
    te = _retarget(test, features, nominal).without_training_wheel()
    fit = fit_dataset(tr, GPConfig(max_points=n, holdout_fraction=0.0, seed=seed))
    m = evaluate(fit.model, te.features, te.targets)
    ex = benchmark_predictor(fit.model, n_queries=300, variance="exact")
    sub = benchmark_predictor(ResidualPredictor(fit.model, variance="subset"), n_queries=300)
    return AblationRow(
        features=features,
        nominal=nominal,
        n_train=fit.model.n_train,
        fit_time_s=fit.report.fit_time_s,
        predict_exact_us=ex["mean_var_us"],
        predict_subset_us=sub["mean_var_us"],
        rmse_nominal=tuple(float(v) for v in m.rmse_nominal),  # type: ignore[arg-type]
        rmse_gp=tuple(float(v) for v in m.rmse_gp),  # type: ignore[arg-type]
        coverage_2sigma=tuple(float(v) for v in m.coverage_2sigma),  # type: ignore[arg-type]
        nll=tuple(float(v) for v in m.nll),  # type: ignore[arg-type]
    )


def markdown(rows: list[AblationRow], header: str = "") -> str:
    """The ablation table as Markdown (roll_dd first: it is what the roll barriers use)."""
    lines = [header] if header else []
    lines += [
        "| features | nominal | N | roll_dd rmse nom -> GP [rad/s^2] | cut | cover 2s | NLL "
        "| x_dd rmse nom -> GP [m/s^2] | cut | cover | y_dd rmse nom -> GP [m/s^2] | cut "
        "| cover | fit [s] | query exact / subset [us] |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---|",
    ]
    for r in rows:
        cells = [r.features, r.nominal, str(r.n_train)]
        for o in (2, 0, 1):
            cells.append(f"{r.rmse_nominal[o]:.3f} -> {r.rmse_gp[o]:.3f}")
            cells.append(f"{100 * r.cut(o):.0f} %")
            cells.append(f"{r.coverage_2sigma[o]:.3f}")
            if o == 2:
                cells.append(f"{r.nll[o]:.2f}")
        cells.append(f"{r.fit_time_s:.0f}")
        cells.append(f"{r.predict_exact_us:.0f} / {r.predict_subset_us:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m learning.ablation", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--train", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--features", default="causal,paper")
    ap.add_argument("--nominals", default="simplified,extended")
    ap.add_argument("--sizes", default="250,1000,3000")
    ap.add_argument("--skip", default="", help="FEATURES:NOMINAL:N,... rows to leave out")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        train, test = load_dataset(args.train), load_dataset(args.test)
        sizes = [int(s) for s in args.sizes.split(",") if s]
    except (LearningFileError, ValueError) as exc:
        print(f"ablation: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skip = {tuple(s.split(":")) for s in args.skip.split(",") if s}
    header = (
        f"Train: `{args.train}` ({len(train)} samples, seeds {train.seeds[:1]}...), "
        f"test: `{args.test}` ({len(test)} samples, seeds {test.seeds[:1]}...); "
        "training-wheel samples left out of both.\n"
    )
    rows: list[AblationRow] = []
    for n in sizes:
        for fs in args.features.split(","):
            for nom in args.nominals.split(","):
                if (fs, nom, str(n)) in skip:
                    continue
                t0 = time.perf_counter()
                row = run_row(train, test, fs, nom, n, args.seed)
                rows.append(row)
                print(
                    f"{fs:8s} {nom:10s} N={row.n_train:5d}: roll_dd cut {100 * row.cut(2):.0f} %, "
                    f"cover {row.coverage_2sigma[2]:.3f} ({time.perf_counter() - t0:.0f} s)",
                    file=sys.stderr,
                    flush=True,
                )
                _write(out / "ablation.md", markdown(rows, header))
                payload: list[dict[str, Any]] = [
                    {**r.__dict__, "outputs": list(TARGET_NAMES)} for r in rows
                ]
                _write(out / "ablation.json", json.dumps(payload, indent=2) + "\n")
    print(markdown(rows, header), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
