"""The paper's learning-based safe ski-stunt controller (no MuJoCo in here).

Note: python-control is also imported as ``control``; this project's package shadows it in
the project's environment on purpose (the layout is fixed), see README and
tests/test_package.py.
"""

SKISTUNT_CONTROL = True  # marker the package test checks, so a foreign "control" is caught
