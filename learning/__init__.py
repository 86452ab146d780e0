"""Residual learning: excitation data, residual targets, one GP per output, fast predictor.

Works on arrays only (no ``twin``, ``scenarios``, MuJoCo or controller imports; only the
pure physics of ``control.params`` and ``control.nominal``). Modules:

* ``samples``    -- :class:`Samples`, the raw state/input/measured-acceleration columns.
* ``features``   -- :class:`FeatureSet` (``causal`` default, ``causal_no_rate``, ``paper``).
* ``residuals``  -- measured minus nominal [x_dd, y_dd, roll_dd] ("simplified"/"extended").
* ``synthetic``  -- excitation samples of the paper's analytic plant, no rollouts.
* ``dataset``    -- :class:`ResidualDataset` (features + targets + raw samples + provenance).
* ``gp``         -- scikit-learn fit -> frozen :class:`ResidualGP` + :class:`FitReport`.
* ``predictor``  -- :class:`ResidualPredictor` (mean, variance, gradients), ``ZeroResidual``.
* ``io``         -- ``.npz`` + embedded JSON save/load, never pickle; ``LearningFileError``.

Typical use::

    from learning.dataset import synthetic_dataset
    from learning.gp import GPConfig, fit_dataset
    from learning.io import load_model, save_model
    from learning.predictor import ResidualPredictor

    fit = fit_dataset(synthetic_dataset(1000, seed=0), GPConfig(),
                      validation=synthetic_dataset(250, seed=1))
    print(fit.report.summary())
    save_model("gp.npz", fit.model)
    gp = ResidualPredictor(load_model("gp.npz"))
    xi = gp.feature_set.vector(x_dot=2.0, y_dot=1.0, roll=0.02, roll_rate=0.1,
                               steer=0.1, speed=2.24, steer_rate=0.0)
    p = gp.predict(xi, mean_grad=True)       # p.mean (3,), p.variance (3,), p.mean_grad (3, 7)
    d_mean_d_roll = gp.mean_grad_roll(xi)    # (3,)
"""
