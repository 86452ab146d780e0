"""Plants behind one interface: the MuJoCo twin (``twin.mujoco_twin``) and the paper's
analytic plant (``twin.analytic``). Importing this package does not import MuJoCo."""
