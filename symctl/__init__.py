"""symctl: symbolic control with sound grid abstractions, worst-case optimal
reach-avoid controllers, and obstacle insertion into operating controllers.

The public Python API (``docs/api.md``)::

    import symctl
    ctrl = symctl.synthesize("specs/tiny/demo.yaml", "artifacts/demo.h5")
    ctrl.value_at([0.6, 0.6, 0.0]), ctrl.input_at([0.6, 0.6, 0.0])
    ctrl.insert_obstacle("x1=3:3.4,x2=3:3.4")
    symctl.verify(ctrl).ok
    symctl.simulate(ctrl, runs=100, seed=1).report

``__all__`` lists the public names; everything else (the modules
``symctl.artifact``, ``symctl.solver``, ...) is internal and may change.
The names are loaded on first use (PEP 562), so ``import symctl`` imports
neither numpy, h5py nor numba.
"""

__version__ = "0.1.0"

#: The public names, and the module each one lives in.
_PUBLIC = {
    "load_spec": "symctl.api",
    "synthesize": "symctl.api",
    "synthesize_files": "symctl.api",
    "open_controller": "symctl.api",
    "insert_obstacle": "symctl.api",
    "verify": "symctl.api",
    "simulate": "symctl.api",
    "recognize": "symctl.api",
    "plan_mission": "symctl.api",
    "run_mission": "symctl.api",
    "Controller": "symctl.api",
    "Simulation": "symctl.api",
    "Recognition": "symctl.api",
    "MissionRun": "symctl.api",
    "Report": "symctl.api",
    "SymctlError": "symctl.errors",
    "SpecError": "symctl.errors",
    "ExpressionError": "symctl.errors",
    "ArtifactError": "symctl.errors",
    "ArtifactWriteError": "symctl.errors",
    "InputError": "symctl.errors",
    "OutputError": "symctl.errors",
    "SynthesisError": "symctl.errors",
    "ClusterError": "symctl.errors",
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    mod = _PUBLIC.get(name)
    if mod is None:
        # (also how `from symctl import artifact` finds the submodule)
        raise AttributeError(f"module 'symctl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(mod), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
