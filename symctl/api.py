"""The public Python API of symctl: the operations of the command line as
functions and objects for scripts and notebooks.

Re-exported from :mod:`symctl` (``symctl.synthesize``, ``symctl.Controller``,
...; see ``symctl.__all__`` and ``docs/api.md``).  Every function returns
numpy arrays and the same reports the command line prints with ``--json``:
a :class:`Report` is a ``dict`` with the same keys and values (timings
aside), so ``json.dumps(report)`` prints what ``symctl ... --json`` prints.
Errors are the exceptions of :mod:`symctl.errors` (``SpecError``,
``ArtifactError``, ``InputError``, ...), each with a one-line message.

Importing this module costs numpy only: h5py (the controller file) and
numba (the kernels) are imported by the functions that need them, as the
command line does (``open_controller`` and ``Controller.info`` never load
numba; a small stopgap insertion runs on numpy alone).
"""

from __future__ import annotations

import copy as _copy
import io
import json
import os
import time
from collections.abc import Mapping

import numpy as np

from .errors import InputError, OutputError

#: Controller files at least this large start loading the bit-row kernel
#: while :func:`insert_obstacle` reads them (a large insertion into a large
#: grid runs it); a small insertion runs on numpy alone and never loads numba.
WARM_UP_BYTES = 8 << 20


# ------------------------------------------------------------------ reports
class Report(dict):
    """A report: a ``dict`` with the keys and values that the command line
    prints as JSON (``docs/cli.md`` lists them per command), whose keys also
    read as attributes (``report.winning_cells``).

    Values are plain Python (``int``, ``float``, ``str``, ``bool``, ``None``,
    lists and dicts), so ``json.dumps(report)`` always works.
    """

    __slots__ = ()

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"report has no key {name!r}; keys: "
                                 + ", ".join(map(str, self))) from None

    def __dir__(self):
        return sorted(set(dir(dict)) | {k for k in self if isinstance(k, str) and k.isidentifier()})

    def __repr__(self):
        return f"Report({dict.__repr__(self)})"

    def to_json(self):
        """The report as one line of JSON, as ``--json`` prints it: str."""
        return json.dumps(self)


def _ro(a):
    """A read-only view of ``a`` (the controller's own arrays stay writable
    for the insertions; a caller cannot change them by accident)."""
    if a is None:
        return None
    v = a.view()
    v.flags.writeable = False
    return v


def _progress2(progress, phase):
    """A ``(done, total)`` callback from a ``(phase, done, total)`` one."""
    if progress is None:
        return None
    return lambda done, total: progress(phase, done, total)


# ------------------------------------------------------------------ specs
def load_spec(spec, source=None):
    """Parse and validate a spec (``docs/spec-format.md``).

    Parameters
    ----------
    spec : str, os.PathLike or mapping
        A path to a YAML spec, YAML text (a string with a newline), or the
        spec as a mapping (what ``yaml.safe_load`` gives; it is stored in
        the controller file as YAML).
    source : str, optional
        The name error messages use (default: the path, or ``"spec"``).

    Returns
    -------
    OdeSpec or FiniteSpec
        The validated spec.  Stable attributes: ``name``, ``kind`` (``"ode"``
        or ``"finite"``), ``objective`` (``"reach-avoid"`` or ``"safety"``),
        ``state_names`` and ``input_names`` (lists of str), ``text`` (the
        YAML), ``source``, ``description``; for ``kind: ode`` also ``tau``
        (the sampling time, float), ``disturbance`` and
        ``measurement_error`` ((d,) float64 half-widths) and ``f`` (the
        vector field, ``f(x, u) -> (d, M)`` for ``x`` (d, M) and ``u`` (m, M),
        float64).

    Raises
    ------
    SpecError
        For any mistake, naming the key path, the bad value and what was
        expected.
    """
    from .spec import load_spec as _load

    if isinstance(spec, Mapping):
        import yaml

        from .errors import SpecError

        try:
            text = yaml.safe_dump(_plain(spec), sort_keys=False, default_flow_style=None)
        except yaml.YAMLError as e:
            raise SpecError("", f"the spec mapping cannot be written as YAML: "
                            f"{' '.join(str(e).split())}", source or "spec") from None
        return _load(text, source=source or "spec")
    return _load(spec, source=source)


def _plain(v):
    """A mapping's content as plain YAML types (numpy scalars and arrays,
    tuples and other mappings converted)."""
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    return v


def _as_spec(spec):
    if hasattr(spec, "kind") and hasattr(spec, "text") and hasattr(spec, "state_names"):
        return spec
    return load_spec(spec)


# ------------------------------------------------------------------ controller
def _copy_artifact(art):
    """An artifact whose controller, sets and history can change without
    touching ``art`` (the abstraction and the cached kernel arrays, which
    insertions only read, are shared)."""
    c = _copy.copy(art)
    c.controller = art.controller.copy()
    c.history = _copy.deepcopy(art.history)
    c.meta = dict(art.meta)
    return c


class Controller:
    """A symbolic controller: the controller of a spec with its abstraction,
    its sets and its value function, in memory.

    Made by :func:`synthesize` and :func:`open_controller` (not constructed
    directly).  Cells are numbered row-major over the grid (the last state
    fastest), as in the controller file; every per-cell array has the
    length ``n_cells`` and reshapes to the grid with ``as_grid``.  The
    arrays are read-only views of the controller's own (an insertion leaves
    the arrays returned before it unchanged).

    Attributes
    ----------
    path : str or None
        The file it was opened from or last saved to.
    name : str
        The spec's name.
    kind : {"ode", "finite"}
    objective : {"reach-avoid", "safety"}
    state_names, input_names : tuple of str
    n_cells, n_inputs : int
    value : ndarray (n_cells,), float64
        Reach-avoid: the worst-case cost to the target, ``inf`` where the
        target cannot be reached for sure (after a stopgap insertion see
        ``value_semantics``).  Safety: 0 on the winning set, ``inf`` elsewhere.
    input : ndarray (n_cells,), int32
        The input index per cell (into ``inputs`` and ``input_names``), -1
        where the cell has no input, -2 on a target cell (the loop stops).
        Safety: the first allowed input, -1 outside the winning set.
    allowed : ndarray (n_cells, n_inputs), bool, or None
        Safety: ``allowed[c, u]`` is true when input ``u`` keeps cell ``c`` in
        the winning set (the permissive controller).  None for reach-avoid.
    winning : ndarray (n_cells,), bool
        The cells with a finite value (targets included; safety: the
        maximal controlled-invariant set).
    target, obstacle : ndarray (n_cells,), bool
        The target cells (none for safety) and the obstacle cells, inserted
        obstacles included.
    safe : ndarray (n_cells,), bool, or None
        Safety: the safe cells (obstacles not removed); None for reach-avoid.
    inputs : ndarray (n_inputs, m), float64, or None
        The value of every input symbol (``kind: ode``); None for finite
        systems.
    lower, upper, width : ndarray (d,), float64, or None
        The grid's domain and cell widths (``kind: ode``).
    counts : ndarray (d,), int64, or None
        Cells per state dimension.
    periodic : ndarray (d,), bool, or None
    shape : tuple of int
        ``tuple(counts)`` (``(n_cells,)`` for a finite system).
    axes : tuple of ndarray (counts[i],), float64, or None
        The cell centres along each state dimension.
    optimal : bool
    value_semantics : {"optimal", "lower-bound", "closed-loop", "stale", "safety"}
        What ``value`` holds (``docs/insertion.md``).
    history : list of dict
        The obstacles inserted since synthesis, oldest first (as ``symctl
        info`` lists them).
    spec_text : str
        The spec as written (YAML), stored in the file.
    synthesis_report : Report or None
        From :func:`synthesize`: the ``symctl synthesize --json`` summary.
    """

    def __init__(self, artifact, path=None, spec=None, synthesis_report=None):
        self._art = artifact
        self.path = None if path is None else os.fspath(path)
        self._spec = spec
        self.synthesis_report = synthesis_report

    # -- identity
    @property
    def name(self):
        return self._art.name

    @property
    def kind(self):
        return self._art.kind

    @property
    def objective(self):
        return self._art.objective

    @property
    def state_names(self):
        return tuple(self._art.state_names)

    @property
    def input_names(self):
        return tuple(self._art.input_names)

    @property
    def n_cells(self):
        return self._art.n_cells

    @property
    def n_inputs(self):
        return self._art.n_inputs

    @property
    def spec_text(self):
        return self._art.spec_text

    @property
    def spec(self):
        """The embedded spec, validated (as :func:`load_spec` returns it)."""
        if self._spec is None:
            self._spec = load_spec(self._art.spec_text,
                                   source=f"{self.path or self.name} (embedded spec)")
        return self._spec

    @property
    def optimal(self):
        return bool(self._art.optimal)

    @property
    def value_semantics(self):
        return self._art.value_semantics

    @property
    def history(self):
        return _copy.deepcopy(self._art.history)

    # -- arrays
    @property
    def value(self):
        return _ro(self._art.controller.value)

    @property
    def input(self):
        return _ro(self._art.controller.input)

    @property
    def allowed(self):
        return _ro(self._art.controller.allowed) if self._art.safety else None

    @property
    def winning(self):
        return _ro(np.isfinite(self._art.controller.value))

    @property
    def target(self):
        return _ro(self._art.target)

    @property
    def obstacle(self):
        return _ro(self._art.obstacle)

    @property
    def safe(self):
        return _ro(self._art.safe) if self._art.safety else None

    @property
    def inputs(self):
        ab = self._art.abstraction
        return None if ab is None else _ro(ab.inputs)

    # -- the grid
    @property
    def _grid(self):
        return self._art.grid

    @property
    def lower(self):
        return None if self._grid is None else _ro(self._grid.lower)

    @property
    def upper(self):
        return None if self._grid is None else _ro(self._grid.upper)

    @property
    def width(self):
        return None if self._grid is None else _ro(self._grid.width)

    @property
    def counts(self):
        return None if self._grid is None else _ro(self._grid.counts)

    @property
    def periodic(self):
        return None if self._grid is None else _ro(self._grid.periodic)

    @property
    def shape(self):
        g = self._grid
        return (self.n_cells,) if g is None else tuple(int(c) for c in g.counts)

    @property
    def axes(self):
        g = self._grid
        if g is None:
            return None
        return tuple(g.lower[i] + (np.arange(int(g.counts[i])) + 0.5) * g.width[i]
                     for i in range(g.ndim))

    def as_grid(self, a):
        """A per-cell array reshaped to the grid.

        Parameters
        ----------
        a : array_like (n_cells, ...)

        Returns
        -------
        ndarray (counts[0], ..., counts[d-1], ...)
            A view where possible (``ctrl.as_grid(ctrl.winning)[:, :, k]`` is
            the slice ``k`` of the last state).
        """
        a = np.asarray(a)
        if a.shape[:1] != (self.n_cells,):
            raise InputError(f"as_grid: expected an array of {self.n_cells} cells, got shape "
                             f"{a.shape}")
        return a.reshape(self.shape + a.shape[1:])

    def cell_centers(self, cells=None):
        """Centres of cells (``kind: ode``).

        Parameters
        ----------
        cells : array_like of int, optional
            Flat cell indices (default: every cell, in order).

        Returns
        -------
        ndarray (M, d), float64
        """
        g = self._need_grid("cell_centers")
        idx = np.arange(g.size) if cells is None else np.asarray(cells, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= g.size):
            raise InputError(f"cell_centers: cell indices must lie in 0 .. {g.size - 1}")
        return g.centers(idx.reshape(-1)).T.reshape(idx.shape + (g.ndim,))

    def axis_index(self, state, value):
        """The index along one state dimension of the cells that contain
        ``value`` (for slices: ``as_grid(a)[:, :, ctrl.axis_index("x3", 0)]``).

        Parameters
        ----------
        state : str or int
            A state name or dimension.
        value : float

        Returns
        -------
        int
        """
        g = self._need_grid("axis_index")
        i = self._dim(state)
        rel = (float(value) - g.lower[i]) / g.width[i]
        n = int(g.counts[i])
        if g.periodic[i]:
            return int(np.floor(rel)) % n
        if not g.lower[i] <= value <= g.upper[i]:
            raise InputError(f"{self.state_names[i]} = {value:g} lies outside the domain "
                             f"[{g.lower[i]:g}, {g.upper[i]:g}]")
        return min(int(np.floor(rel)), n - 1)

    def _dim(self, state):
        if isinstance(state, str):
            if state not in self.state_names:
                raise InputError(f"unknown state {state!r}; states: {', '.join(self.state_names)}")
            return self.state_names.index(state)
        i = int(state)
        if not 0 <= i < len(self.state_names):
            raise InputError(f"state dimension {i} out of range 0 .. {len(self.state_names) - 1}")
        return i

    def _need_grid(self, what):
        if self._grid is None:
            raise InputError(f"{what}: this controller is a finite system (kind: finite); it "
                             "has states, not a grid")
        return self._grid

    # -- lookups
    def cell_of(self, x):
        """The cell of a point (or of many).

        Parameters
        ----------
        x : array_like (d,) or (M, d), float
            States (``kind: ode``); for a finite system a state index or name,
            or a list of them.

        Returns
        -------
        int, or ndarray (M,) int64
            The flat cell index, -1 outside the domain.
        """
        if self._grid is None:
            names = list(self.state_names)

            def one(s):
                if isinstance(s, str):
                    if s not in names:
                        raise InputError(f"unknown state {s!r}; states: {', '.join(names[:20])}")
                    return names.index(s)
                i = int(s)
                return i if 0 <= i < self.n_cells else -1

            if isinstance(x, (str, int, np.integer)):
                return one(x)
            return np.array([one(s) for s in x], dtype=np.int64)
        p = np.asarray(x, dtype=np.float64)
        d = self._grid.ndim
        if p.shape[-1:] != (d,) or p.ndim > 2:
            raise InputError(f"expected a state of {d} coordinates ({', '.join(self.state_names)}) "
                             f"or an (M, {d}) array, got shape {p.shape}")
        c = self._grid.locate(np.atleast_2d(p))
        return int(c[0]) if p.ndim == 1 else c

    def value_at(self, x):
        """The value of the cell of ``x`` (``inf`` outside the domain).

        Parameters
        ----------
        x : array_like (d,) or (M, d)
            As :meth:`cell_of`.

        Returns
        -------
        float, or ndarray (M,) float64
        """
        c = self.cell_of(x)
        v = self._art.controller.value
        out = np.where(np.asarray(c) >= 0, v[np.maximum(c, 0)], np.inf)
        return float(out) if np.ndim(c) == 0 else out

    def symbol_at(self, x):
        """The input index of the cell of ``x``: -1 where it has no input
        (outside the domain too), -2 on a target cell.

        Returns
        -------
        int, or ndarray (M,) int32
        """
        c = self.cell_of(x)
        inp = self._art.controller.input
        out = np.where(np.asarray(c) >= 0, inp[np.maximum(c, 0)], -1).astype(np.int32)
        return int(out) if np.ndim(c) == 0 else out

    def input_at(self, x):
        """The input the controller applies at ``x`` (``kind: ode``): the
        value of the cell's input symbol; ``nan`` where there is none
        (outside the domain, no symbol, or a target cell, where the loop
        stops).  For a safety controller the first allowed input (any
        allowed input keeps the loop safe; ``allowed_at`` lists them).

        Parameters
        ----------
        x : array_like (d,) or (M, d), float

        Returns
        -------
        ndarray (m,) or (M, m), float64
        """
        self._need_grid("input_at")
        s = np.asarray(self.symbol_at(x))
        U = self._art.abstraction.inputs
        out = np.where((s >= 0)[..., None], U[np.maximum(s, 0)], np.nan)
        return out

    def allowed_at(self, x):
        """The inputs a safety controller allows at ``x``.

        Parameters
        ----------
        x : array_like (d,) or (M, d)
            As :meth:`cell_of`.

        Returns
        -------
        ndarray (n_inputs,) or (M, n_inputs), bool
            All false outside the domain and the winning set.
        """
        if not self._art.safety:
            raise InputError("allowed_at: a reach-avoid controller has one input per cell; use "
                             "symbol_at or input_at")
        c = np.asarray(self.cell_of(x))
        A = self._art.controller.allowed
        return np.where((c >= 0)[..., None], A[np.maximum(c, 0)], False)

    # -- reports and files
    def info(self):
        """What ``symctl info FILE --json`` prints for this controller.

        Returns
        -------
        Report
            ``file`` and ``file_bytes`` are the path and size of the file
            the controller was opened from or saved to (None without one);
            the other keys describe the controller in memory.
        """
        return Report(_summarize(self._art, self.path))

    def save(self, path=None):
        """Write the controller file, atomically (a temporary file beside
        it, fsynced and renamed over it: the old file or the new, never a
        mix).

        Parameters
        ----------
        path : str or os.PathLike, optional
            Default: :attr:`path`, the file it came from.

        Returns
        -------
        str
            The path written; :attr:`path` from now on.

        Raises
        ------
        InputError
            No path, or its directory does not exist.
        ArtifactWriteError
            The file could not be written (it is then untouched).
        """
        from . import artifact
        from . import __version__

        if path is None:
            path = self.path
        if path is None:
            raise InputError("save: no path given, and this controller has no file yet")
        path = os.fspath(path)
        out_dir = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(out_dir):
            raise InputError(f"output directory {out_dir} does not exist")
        meta = self._art.meta
        meta.setdefault("created", _now())
        artifact.save(path, self._art)
        meta.update(format_major=artifact.FORMAT_MAJOR, format_minor=artifact.FORMAT_MINOR,
                    symctl_version=__version__, format=artifact.FORMAT_NAME)
        self.path = path
        return path

    def copy(self):
        """An independent copy in memory (its :attr:`path` is None, so that
        saving it cannot overwrite the original by accident)."""
        return Controller(_copy_artifact(self._art), None, self._spec, self.synthesis_report)

    # -- operations
    def insert_obstacle(self, boxes=None, *, states=(), mode="stopgap", evaluate=False):
        """Insert a new obstacle into the controller, in memory (``save``
        writes it; :func:`insert_obstacle` patches a file in place).

        Parameters
        ----------
        boxes : box or list of boxes, optional
            Grid controllers.  A box is a string as ``--box`` takes it
            (``"x1=3:3.4,x2=3:3.4"``: states not named are unbounded;
            ``"3:3.4,3:3.4,R"``: one interval per state), a mapping ``state
            -> [lo, hi]`` (as a spec's ``obstacles``), or one ``(lo, hi)``
            per state (``None`` or ``inf``: unbounded).  The obstacle is
            the union, outer-approximated on the grid.
        states : list of str or int, optional
            Finite systems: the states to forbid (names or indices).
        mode : {"stopgap", "optimal"}
            ``stopgap``: Alg. 1 of the paper (safety only; the values become
            a lower bound); ``optimal``: the exact repair, equal to a full
            re-synthesis.  The same for a safety controller.
        evaluate : bool
            Stopgap only: re-evaluate the values as the worst-case cost of
            the patched closed loop.

        Returns
        -------
        Report
            The keys of ``symctl insert-obstacle --json`` but ``file`` and
            ``dry_run`` (``docs/cli.md``): ``obstacle_cells``,
            ``newly_forbidden``, ``switched``, ``lost_symbol``, ...  The insertion is also recorded
            in :attr:`history`.
        """
        names = list(self.state_names)
        parsed = _parse_boxes(boxes, names)
        if not parsed and not states:
            raise InputError("no obstacle given: pass boxes (grid controllers) or states "
                             "(finite systems)")
        if not self._art.safety and mode == "stopgap":
            # the stopgap patches the arrays in place: keep those handed out
            self._art.controller = self._art.controller.copy()
        rep = _insert(self._art, parsed, states, mode, evaluate)
        return Report(rep.as_dict(), objective=self.objective)

    def verify(self, *, progress=None):
        """The independent check of ``symctl verify``; see :func:`verify`."""
        return verify(self, progress=progress)

    def simulate(self, x0=None, **kwargs):
        """Closed-loop simulation on the spec's ODE; see :func:`simulate`
        (the controller itself is not changed by injections)."""
        return simulate(self, x0, **kwargs)

    def __repr__(self):
        win = int(np.isfinite(self._art.controller.value).sum())
        where = f", {self.path}" if self.path else ""
        return (f"<symctl.Controller {self.name!r}: {self.objective}, {self.kind}, "
                f"{self.n_cells} cells, {self.n_inputs} inputs, {win} winning{where}>")


def _now():
    import datetime as _dt

    return _dt.datetime.now(_dt.timezone.utc).isoformat()


def _parse_boxes(boxes, names):
    from .userinput import to_boxes

    return to_boxes(boxes, names, "box")


def _insert(art, parsed, states, mode, evaluate):
    """Insert into ``art`` in memory and record the history entry: the
    InsertionReport."""
    from .insertion import history_entry, insert, obstacle_cells

    mask = obstacle_cells(art, parsed, states)
    rep = insert(art, mask, mode, evaluate=evaluate)
    art.history.append(history_entry(rep, parsed, states, list(art.state_names)))
    return rep


def _summarize(a, path):
    """The ``symctl info --json`` summary of an artifact."""
    from . import __version__

    ctrl = a.controller
    win = np.isfinite(ctrl.value)
    major, minor = a.meta.get("format_major"), a.meta.get("format_minor")
    if major is None:  # not written yet: the format it will be written in
        from .artifact import FORMAT_MAJOR, FORMAT_MINOR

        major, minor = FORMAT_MAJOR, FORMAT_MINOR
    d = {
        "file": path,
        "spec": a.name,
        "kind": a.kind,
        "objective": a.objective,
        "format_version": f"{major}.{minor}",
        "symctl_version": a.meta.get("symctl_version", __version__),
        "created": a.meta.get("created"),
        "spec_sha256": a.spec_sha256,
        "cells": a.n_cells,
        "inputs": a.n_inputs,
        "pairs": a.n_cells * a.n_inputs,
        "winning_cells": int(win.sum()),
        "target_cells": int((a.target & ~a.obstacle).sum()),
        "obstacle_cells": int(a.obstacle.sum()),
        "cells_with_symbol": int((ctrl.input >= 0).sum()),
        "optimal": bool(a.optimal),
        "value_semantics": a.value_semantics,
        "max_value": float(ctrl.value[win].max()) if win.any() else None,
        "file_bytes": os.path.getsize(path) if path is not None and os.path.isfile(path) else None,
        "state_names": list(a.state_names),
        "input_names": list(a.input_names),
        "insertions": _copy.deepcopy(a.history),
    }
    if a.safety:
        from .safety import row_count

        allowed = ctrl.allowed
        per_cell = row_count(allowed)
        n_win = int(win.sum())
        d["safe_cells"] = int((a.safe & ~a.obstacle).sum())
        d["allowed_pairs"] = int(allowed.sum())
        d["allowed_inputs_per_winning_cell"] = (
            {"mean": d["allowed_pairs"] / n_win, "min": int(per_cell[win].min()),
             "max": int(per_cell[win].max())} if n_win else None)
        del d["max_value"]
    if a.kind == "ode":
        g = a.grid
        d["grid"] = {
            "counts": g.counts.tolist(), "lower": g.lower.tolist(), "upper": g.upper.tolist(),
            "width": g.width.tolist(), "periodic": g.periodic.tolist(),
        }
        d["dependent_dims"] = [a.state_names[i] for i in a.abstraction.dep_dims]
    return d


def open_controller(path):
    """Open and validate a controller file (``docs/artifact-format.md``).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Controller

    Raises
    ------
    ArtifactError
        The file is missing, not HDF5, not a symctl controller, damaged or
        of a newer major format.
    """
    from . import artifact

    path = os.fspath(path)
    return Controller(artifact.load(path), path)


def _controller(c):
    """A Controller from a Controller or a path."""
    if isinstance(c, Controller):
        return c
    if isinstance(c, (str, os.PathLike)):
        return open_controller(c)
    raise InputError(f"expected a symctl.Controller or the path of a controller file, got "
                     f"{type(c).__name__}")


# ------------------------------------------------------------------ synthesis
def synthesize(spec, output=None, *, progress=None, workers=None, scheduler=None, client=None,
               blocks=None, cut=None):
    """Abstract the plant of a spec and synthesize its controller: the
    worst-case optimal reach-avoid controller, or for ``objective: safety``
    the maximal permissive safety controller (``symctl synthesize``).

    Parameters
    ----------
    spec : str, os.PathLike, mapping, OdeSpec or FiniteSpec
        A spec file, YAML text, a mapping (see :func:`load_spec`) or a
        loaded spec.
    output : str or os.PathLike, optional
        Also write the controller file here (atomically); its directory
        must exist.  Required with the options below.
    progress : callable, optional
        ``progress(phase, done, total)`` while it works (phases
        ``"abstraction"`` and ``"solve"``); symctl never prints.
    workers, scheduler, client : optional
        Block-decomposed synthesis on a Dask cluster (``docs/distributed.md``):
        a local cluster of ``workers`` processes, the cluster of the
        ``scheduler`` at an address or scheduler file, or an existing
        ``distributed.Client``.  The file is written block by block; the
        controller equals the in-process one cell by cell.
    blocks : int, optional
        The number of blocks (default: one per worker); without a cluster
        the blocks run one after another in this process.
    cut : str, optional
        The dimensions to cut, as ``--cut`` takes them (``"x4=13"``,
        ``"x3:2,x4:4"``).

    Returns
    -------
    Controller
        With :attr:`Controller.synthesis_report`, the ``symctl synthesize
        --json`` summary (``output`` None and no ``write`` time without a
        file).  After a block-decomposed synthesis it is read back from
        ``output`` (the synthesis itself never holds the whole controller in
        this process; :func:`synthesize_files` does not read it back).

    Raises
    ------
    SpecError, SynthesisError, InputError, ArtifactWriteError, ClusterError
    """
    from .synthesis import synthesize as _synth

    if any(v is not None for v in (workers, scheduler, client, blocks, cut)):
        if output is None:
            raise InputError("a block-decomposed synthesis (workers, scheduler, client, blocks, "
                             "cut) writes its controller file block by block: give output")
        s = _as_spec(spec)
        rep = synthesize_files([s], output, workers=workers, scheduler=scheduler,
                               client=client, blocks=blocks, cut=cut, progress=progress)[0]
        ctrl = open_controller(output)
        ctrl.synthesis_report = rep
        return ctrl
    t0 = time.perf_counter()
    s = _as_spec(spec)
    out = None if output is None else os.fspath(output)
    if out is not None:
        out_dir = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(out_dir):
            raise InputError(f"output directory {out_dir} does not exist")
    art, rep = _synth(s, progress=progress)
    ctrl = Controller(art, None, s)
    if out is not None:
        t1 = time.perf_counter()
        ctrl.save(out)
        rep.seconds["write"] = time.perf_counter() - t1
    rep.seconds["process"] = time.perf_counter() - t0
    d = rep.as_dict()
    d.update(spec=s.name, output=out)
    ctrl.synthesis_report = Report(d)
    return ctrl


def _outputs(names, output):
    """Output file per spec: ``output`` itself for one spec (unless it is a
    directory or ends with the path separator), ``DIR/<name>.h5`` for
    several."""
    output = os.fspath(output)
    as_dir = len(names) > 1 or output.endswith(os.sep)
    if not as_dir and os.path.isdir(output):
        raise InputError(f"-o {output} is a directory; give the controller file's name, or "
                         f"end it with {os.sep} to write {os.path.join(output, '')}<spec>.h5")
    if not as_dir:
        out_dir = os.path.dirname(os.path.abspath(output))
        if not os.path.isdir(out_dir):
            raise InputError(f"output directory {out_dir} does not exist")
        return [output]
    parent = os.path.dirname(os.path.abspath(output.rstrip(os.sep)))
    if not os.path.isdir(output):
        if os.path.exists(output):
            raise InputError(f"-o {output}: with several specs -o names a directory; "
                             f"{output} is a file")
        if not os.path.isdir(parent):
            raise InputError(f"output directory {parent} does not exist")
        os.makedirs(output, exist_ok=True)
    outs = [os.path.join(output, n + ".h5") for n in names]
    seen = {}
    for n, o in zip(names, outs):
        if o in seen:
            raise InputError(f"{seen[o]} and {n} would both be written to {o}; rename one")
        seen[o] = n
    return outs


def synthesize_files(specs, output, *, workers=None, scheduler=None, client=None, blocks=None,
                     cut=None, progress=None, on_done=None):
    """Synthesize one or several specs into controller files (``symctl
    synthesize SPEC... -o OUT``), in this process or on a Dask cluster,
    without reading the controllers back.

    Parameters
    ----------
    specs : sequence of (str, os.PathLike, mapping, OdeSpec or FiniteSpec)
        Spec files or loaded specs; all are loaded (and checked) first.
    output : str or os.PathLike
        The controller file for one spec; with several specs (or ending in
        the path separator) a directory, created if its parent exists:
        ``DIR/<spec file stem>.h5`` each (a loaded spec: ``<spec name>.h5``).
    workers, scheduler, client : optional
        A Dask cluster, as in :func:`synthesize`.  One spec is cut into
        blocks; several specs run as one in-process task each on the
        workers (or, with ``blocks``, one after another in blocks).
    blocks, cut : optional
        As in :func:`synthesize`; ``blocks`` without a cluster runs the
        blocks one after another in this process.
    progress : callable, optional
        ``progress(phase, done, total)``.
    on_done : callable, optional
        ``on_done(report)`` as each file is written (in completion order).

    Returns
    -------
    list of Report
        The ``symctl synthesize --json`` summary of each spec, in the order
        of ``specs``.

    Raises
    ------
    SpecError, SynthesisError, InputError, ArtifactWriteError, ClusterError
    """
    import contextlib

    from . import artifact

    t0 = time.perf_counter()
    if isinstance(specs, (str, os.PathLike)) or not specs:
        raise InputError("specs: expected a non-empty list of specs")
    loaded = [_as_spec(s) for s in specs]
    names = [os.path.splitext(os.path.basename(os.fspath(s)))[0]
             if isinstance(s, os.PathLike) or (isinstance(s, str) and "\n" not in s)
             else loaded[i].name for i, s in enumerate(specs)]
    outs = _outputs(names, output)
    n_cluster = sum(v is not None for v in (workers, scheduler, client))
    if n_cluster > 1:
        raise InputError("give either --workers N (a local cluster) or --scheduler ADDRESS "
                         "(or a client), not both")
    distributed = n_cluster == 1
    if blocks is not None and (isinstance(blocks, bool) or not isinstance(blocks, (int, np.integer))
                               or blocks < 1):
        raise InputError(f"--blocks must be an integer >= 1, got {blocks!r}")
    if cut is not None and blocks is None and not distributed:
        raise InputError("--cut needs --blocks B (or --workers/--scheduler)")
    blockwise = blocks is not None or (distributed and len(loaded) == 1) or cut is not None
    cuts = [None] * len(loaded)  # per spec: its own state names decide the dimensions
    if blockwise:
        from .blocks import parse_cut

        for i, s in enumerate(loaded):
            if cut is not None:
                if s.kind != "ode":
                    raise InputError(f"{s.source or s.name}: --cut applies to grids (kind: ode)")
                cuts[i] = parse_cut(cut, list(s.state_names))
    # the cuts, planned before a cluster starts (a cut that cannot be made
    # fails in a fraction of a second); with --scheduler and no --blocks the
    # block count is the cluster's worker count, known once connected
    plans = [None] * len(loaded)
    n_plan = blocks if blocks is not None else workers if workers is not None else (
        None if distributed else 1)
    if blockwise and n_plan is not None:
        from .blocks import plan_blocks

        for i, s in enumerate(loaded):
            plans[i] = plan_blocks(s, n_plan, cuts[i], exact=blocks is not None)
    reports = [None] * len(loaded)

    def finish(i, d):
        d.update(spec=loaded[i].name, output=outs[i])
        reports[i] = Report(d)
        if on_done is not None:
            on_done(reports[i])

    def inprocess(i):
        t1 = time.perf_counter()
        d = dict(synthesize(loaded[i], outs[i], progress=progress).synthesis_report)
        d["seconds"]["process"] = time.perf_counter() - (t0 if len(loaded) == 1 else t1)
        finish(i, d)

    if not distributed and not blockwise:
        for i in range(len(loaded)):
            inprocess(i)
        return reports
    if client is not None:
        ctx = contextlib.nullcontext(client)
    elif distributed:
        from .distributed import cluster

        ctx = cluster(workers=workers, scheduler=scheduler)
    else:
        ctx = contextlib.nullcontext(None)
    with ctx as c:
        if blockwise:
            from .distributed import synthesize_blocks

            for i, s in enumerate(loaded):
                t1 = time.perf_counter()
                d = synthesize_blocks(s, c, outs[i], n_blocks=blocks, cut=cuts[i],
                                      progress=progress, plan=plans[i])
                d["seconds"]["process"] = time.perf_counter() - (t0 if len(loaded) == 1 else t1)
                finish(i, d)
        else:
            from .distributed import map_specs

            def done(i, art, rep):
                t1 = time.perf_counter()
                artifact.save(outs[i], art)
                rep.seconds["write"] = time.perf_counter() - t1
                rep.seconds["process"] = time.perf_counter() - t0
                finish(i, rep.as_dict())

            map_specs(c, loaded, done)
    return reports


# ------------------------------------------------------------------ insertion
def insert_obstacle(path, boxes=None, *, states=(), boxes_file=None, mode="stopgap",
                    evaluate=False, dry_run=False, lock_timeout=30.0):
    """Insert a new obstacle into a controller file and patch it in place
    (``symctl insert-obstacle``): under the file's exclusive writer lock,
    replaced atomically (the old controller or the new, never a mix, even
    if the process is killed), the insertion recorded in the file.

    Parameters
    ----------
    path : str or os.PathLike
        The controller file.
    boxes, states, mode, evaluate
        As :meth:`Controller.insert_obstacle`.
    boxes_file : str or os.PathLike, optional
        A YAML file of boxes (``--boxes``: a list of mappings ``state: [lo,
        hi]``, or a mapping with the key ``boxes``).
    dry_run : bool
        Compute and report, do not write the file (the lock is still taken).
    lock_timeout : float
        Seconds to wait for another writer of the same file.

    Returns
    -------
    Report
        The ``symctl insert-obstacle --json`` summary.
    """
    from . import artifact
    from .insertion import warm_up

    path = os.fspath(path)
    t0 = time.perf_counter()
    try:
        if os.path.getsize(path) >= WARM_UP_BYTES:
            warm_up()  # the JIT cache loads while the file is read
    except OSError:
        pass  # (load reports a missing file)
    if not dry_run:
        artifact.check_writable(path)
    if boxes is None and boxes_file is None and not states:
        raise InputError("no obstacle given: pass boxes, boxes_file or states")
    with artifact.locked(path, timeout=lock_timeout):
        art = artifact.load(path)
        t_load = time.perf_counter()
        names = list(art.state_names)
        parsed = _parse_boxes(boxes, names)
        if boxes_file is not None:
            from .userinput import load_box_file

            parsed += tuple(load_box_file(os.fspath(boxes_file), names))
        rep = _insert(art, parsed, states, mode, evaluate)
        rep.seconds["load"] = t_load - t0
        if not dry_run:
            t_w = time.perf_counter()
            Controller(art, path).save(path)
            rep.seconds["write"] = time.perf_counter() - t_w
    rep.seconds["process_total"] = time.perf_counter() - t0
    d = rep.as_dict()
    d.update(file=path, dry_run=bool(dry_run), objective=art.objective)
    return Report(d)


# ------------------------------------------------------------------ verification
def verify(controller, *, progress=None, engine="auto"):
    """Check a controller with code independent of the solver (``symctl
    verify``): every cell with a symbol steers into valid cells only, and a
    file marked optimal satisfies the Bellman equation; a safety controller
    is invariant, its permissive sets exact and its winning set the
    greatest fixpoint.

    Parameters
    ----------
    controller : Controller, str or os.PathLike
        A controller, or the path of a controller file.
    progress : callable, optional
        ``progress("verify", done, total)``.
    engine : {"auto", "kernel", "numpy"}
        How successors are enumerated (``--engine``): the numba kernels of
        the checker, its plain numpy reference, or ``auto`` (numpy on small
        files, so that numba is not loaded; the kernels otherwise).  Every
        engine gives the same report.

    Returns
    -------
    Report
        The ``symctl verify --json`` report: ``ok``, ``violation_count``,
        ``violations`` (at most 100, each ``{kind, cell, input}``), ...
    """
    from .verification import verify as _verify

    c = _controller(controller)
    rep = _verify(c._art, progress=_progress2(progress, "verify"), engine=engine)
    return Report(dict(rep.as_dict(), file=c.path))


# ------------------------------------------------------------------ simulation
class Simulation:
    """Closed-loop runs of :func:`simulate`.

    Attributes
    ----------
    states : ndarray (T + 1, M, d), float64
        The true states of the ``M`` runs at the sampling instants; ``nan``
        after a run stopped.
    measured : ndarray (T + 1, M, d), float64
        What the controller saw (the states plus the measurement error).
    inputs : ndarray (T, M, m), float64
        The applied inputs (``nan`` after the stop).
    cells : ndarray (T + 1, M), int64
        The cells of the states (-1 outside the domain or after the stop).
    outcome : ndarray (M,), str
        ``target``, ``no-symbol``, ``lost-symbol``, ``domain-exit``,
        ``obstacle-hit``, ``max-steps``; for a safety controller ``safe``
        or ``unsafe`` instead of ``target`` and ``max-steps``.
    steps : ndarray (M,), int64
        Steps each run took.
    cost : ndarray (M,), float64
        The accumulated running cost of the abstraction.
    bound : ndarray (M,), float64
        The value of the first cell: the guaranteed upper bound of ``cost``
        for a run that reaches the target without injections.
    switches : ndarray (M,), int64
        Input changes per run (the input rule of a safety controller keeps
        the input while the cell allows it).
    t : ndarray (T + 1,), float64
        The sampling instants.

        Simulated with ``trajectories=False``, ``states``, ``measured``,
        ``inputs``, ``cells`` and ``t`` are ``None``, and :meth:`trajectory`
        and :meth:`to_csv` raise :class:`InputError`.
    injections : list of dict
        Per injected obstacle: ``step``, ``mode``, ``latency_ms`` and the
        insertion's counts (as in the report).
    report : Report
        The ``symctl simulate --json`` summary: of the run for one start
        state (``x0`` of shape (d,)), else of the batch (``--runs``).
    state_names, input_names : tuple of str
    """

    def __init__(self, tr, art, tau, batch, report):
        self._tr = tr
        self._names = tuple(art.state_names)
        self._inames = tuple(art.input_names)
        self._noisy = bool(np.any(art.abstraction.measurement_error))
        self._tau = tau
        self._batch = batch
        self.report = report
        self.state_names, self.input_names = self._names, self._inames
        self.states, self.measured, self.inputs = tr.states, tr.measured, tr.inputs
        self.cells, self.steps, self.cost, self.bound = tr.cells, tr.steps, tr.cost, tr.bound
        self.switches = tr.switches
        self.outcome = np.array(tr.outcome, dtype=str)
        self.t = None if tr.states is None else np.arange(tr.states.shape[0]) * tau
        self.injections = list(report.get("insertions", []))

    @property
    def runs(self):
        """Number of runs ``M``: int."""
        return int(self.steps.shape[0])

    def _recorded(self, what):
        if self.states is None:
            raise InputError(f"{what}: this simulation kept no trajectories "
                             "(simulate(..., trajectories=False))")

    def trajectory(self, run=0):
        """The states of one run up to its stop: ndarray (steps + 1, d), float64."""
        self._recorded("trajectory")
        return self.states[: int(self.steps[run]) + 1, run]

    def to_csv(self, file=None):
        """The CSV that ``symctl simulate`` writes (columns ``step,t,<states>,
        <inputs>,cell,mode``; a leading ``run`` column for a batch; the
        measured states after the states when the controller has a
        measurement error).

        Parameters
        ----------
        file : str, os.PathLike or text file, optional
            Where to write it.

        Returns
        -------
        str or None
            The CSV text when ``file`` is None.
        """
        self._recorded("to_csv")
        if file is None:
            buf = io.StringIO()
            self._write_csv(buf)
            return buf.getvalue()
        if hasattr(file, "write"):
            self._write_csv(file)
            return None
        from .outputs import write_all

        # (whole or not at all: a failure leaves the file as it was)
        write_all({file: self._write_csv})
        return None

    def _write_csv(self, fh):
        import csv

        from .simulation import RUNNING

        tr, names, inames, runs = self._tr, self._names, self._inames, self._batch
        w = csv.writer(fh, lineterminator="\n")
        w.writerow((["run"] if runs else []) + ["step", "t"] + list(names)
                   + ([f"measured_{n}" for n in names] if self._noisy else []) + list(inames)
                   + ["cell", "mode"])
        tau = self._tau
        inj_steps = {i.step for i in tr.injections}
        T, M = tr.cells.shape
        for r in range(M):
            last = int(tr.steps[r])
            for t in range(last + 1):
                x = tr.states[t, r]
                if t < last:
                    u = tr.inputs[t, r]
                    mode = "injected" if t in inj_steps else RUNNING
                    ucols = [f"{v:.10g}" for v in u]
                else:
                    mode = tr.outcome[r]
                    ucols = [""] * len(inames)
                row = ([r] if runs else []) + [t, f"{t * tau:.10g}" if tau else ""]
                row += [f"{v:.10g}" for v in x]
                if self._noisy:
                    row += [f"{v:.10g}" for v in tr.measured[t, r]]
                row += ucols + [int(tr.cells[t, r]), mode]
                w.writerow(row)

    def __repr__(self):
        oc = dict(zip(*np.unique(self.outcome, return_counts=True)))
        return (f"<symctl.Simulation: {self.runs} run(s), outcomes "
                + ", ".join(f"{k} {int(v)}" for k, v in oc.items()) + ">")


def _injections(inject, names, mode):
    """Injection objects from ``(step, box or boxes)`` pairs, ``"STEP:BOX"``
    strings or a mapping step -> box(es)."""
    from .simulation import Injection
    from .userinput import split_inject, to_boxes

    if inject is None:
        return []
    items = list(inject.items()) if isinstance(inject, Mapping) else list(inject)
    out = []
    for it in items:
        if isinstance(it, str):
            step, box = split_inject(it, "inject")
        else:
            try:
                step, box = it
            except (TypeError, ValueError):
                raise InputError(f"inject: expected (step, box) pairs or 'STEP:BOX' strings, got "
                                 f"{it!r}") from None
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise InputError(f"inject: the step must be an integer >= 0, got {step!r}")
        out.append(Injection(step=int(step), boxes=to_boxes(box, names, "inject box"), mode=mode))
    return out


def simulate(controller, x0=None, *, runs=None, steps=300, disturbance="random",
             measurement_noise="random", seed=None, inject=None, inject_mode="stopgap",
             persist=False, substeps=None, batch_size=None, workers=None, scheduler=None,
             client=None, trajectories=True):
    """Simulate the closed loop on the spec's real ODE (``symctl simulate``):
    at each sampling instant the state's cell gives the input, held for
    ``tau`` while the ODE is integrated by a fine RK4 with an admissible
    disturbance; a run stops at the target, at a cell without a symbol,
    outside the domain, in an obstacle or after ``steps``.

    Parameters
    ----------
    controller : Controller, str or os.PathLike
        A grid controller (``kind: ode``), or the path of its file.  A
        Controller is not changed: injections patch a copy.
    x0 : array_like (d,) or (M, d), or str, optional
        The start state (one run; it must lie in a cell with a symbol), or
        ``M`` start states; a string ``"0.6,0.6,0"`` is one state.
    runs : int, optional
        Monte Carlo instead of ``x0``: this many runs from random states of
        random winning cells.
    steps : int
        Stop after this many sampling periods.
    disturbance : {"random", "worst-corner", "none"}
    measurement_noise : {"random", "worst-corner", "none"}
        For a controller with a measurement error ``z``: what it sees is
        ``x + e``, ``|e| <= z``.
    seed : int, optional
        Seed of the disturbance and of the Monte Carlo start states.
    inject : list, optional
        Obstacles inserted into the operating controller before a step:
        ``(step, box)`` pairs (a box, or a list of boxes, in any form of
        :meth:`Controller.insert_obstacle`), ``"STEP:BOX"`` strings as
        ``--inject`` takes them, or a mapping ``step -> box``.  The
        insertion kernels are loaded before step 0, so that each
        injection's latency counts the insertion alone.
    inject_mode : {"stopgap", "optimal"}
    persist : bool
        Also write the injected obstacles into the controller's file.
    substeps : int, optional
        RK4 substeps per period (default: twice the spec's).
    batch_size : int, optional
        With ``runs``: simulate in batches of this many runs, each with its
        own random stream (seeds ``seed``, ``seed + 1``, ...; the result
        depends on the batch size, not on where the batches run); default
        on a cluster :func:`symctl.simulation.default_batch_size` (about 64
        batches of 250 to 5,000 runs, by ``runs`` alone), one batch
        otherwise.
    workers, scheduler, client : optional
        With ``runs``: run the batches on a Dask cluster (``--workers N``, a
        local cluster of N processes; ``--scheduler ADDRESS|FILE``; or an
        existing ``distributed.Client``).  The controller must be a file that
        every worker can read; the result equals the in-process batches.
    trajectories : bool
        Keep every run's states, inputs and cells (default).  ``False``
        keeps only what the report needs: memory in proportion to the runs
        instead of runs x steps (``symctl simulate --runs N --json`` without
        ``-o``); the same runs and the same report.

    Returns
    -------
    Simulation
        Its ``report`` is the ``symctl simulate --json`` summary.

    Raises
    ------
    InputError, ArtifactError, ClusterError
    """
    from . import artifact, warmup
    from .simulation import check_start, summary, winning_starts
    from .simulation import simulate as _simulate

    if (x0 is None) == (runs is None):
        raise InputError("give exactly one of x0 (start states) and runs (Monte Carlo)")
    distributed = workers is not None or scheduler is not None or client is not None
    if (distributed or batch_size) and runs is None:
        raise InputError("batch_size, workers and scheduler (--batch-size, --workers, "
                         "--scheduler) apply to a Monte Carlo (runs / --runs N)")
    if sum(v is not None for v in (workers, scheduler, client)) > 1:
        raise InputError("give one of workers (--workers N, a local cluster), scheduler "
                         "(--scheduler ADDRESS) and client, not several")
    if batch_size is not None and (isinstance(batch_size, bool) or
                                   not isinstance(batch_size, (int, np.integer)) or
                                   batch_size < 1):
        raise InputError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    ctrl = _controller(controller)
    if distributed and ctrl.path is None:
        raise InputError("simulating on a cluster reads the controller from its file: save "
                         "it first (Controller.save) and pass the path")
    path = ctrl.path
    if persist:
        if path is None:
            raise InputError("persist: this controller has no file (save it first)")
        artifact.check_writable(path)
    art = ctrl._art
    if art.kind != "ode":
        raise InputError(f"{path or ctrl.name}: simulate needs a controller of an ODE spec; this "
                         "one is a finite system")
    spec = ctrl.spec
    names = list(art.state_names)
    injections = _injections(inject, names, inject_mode)
    if injections and ctrl is controller:
        art = _copy_artifact(art)  # the caller's controller stays as it is
    if x0 is not None:
        from .userinput import to_state

        X0 = x0 if isinstance(x0, str) else np.asarray(x0, dtype=np.float64)
        if isinstance(X0, str) or X0.ndim == 1:
            X0 = to_state(X0, names, "x0")
            check_start(art, X0)
            single = True
        elif X0.ndim == 2:
            for i, x in enumerate(X0):
                check_start(art, to_state(x, names, f"x0[{i}]"))
            single = False
        else:
            raise InputError(f"x0: expected a state (d,) or states (M, d), got shape {X0.shape}")
        X0 = np.atleast_2d(X0)
    else:
        if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
            raise InputError(f"runs must be an integer >= 1, got {runs!r}")
        X0 = winning_starts(art, int(runs), seed=seed)
        single = False
        if distributed and batch_size is None:
            from .simulation import default_batch_size

            batch_size = default_batch_size(runs)

    def persist_cb(ij, a):
        # the same insertion into the file, under its lock, on what the file
        # holds now (another writer may have patched it meanwhile)
        with artifact.locked(path):
            disk = artifact.load(path)
            _insert(disk, ij.boxes, (), ij.mode, False)
            artifact.save(path, disk)

    warm_s = None
    if injections and not distributed:
        # load the insertion kernels and build the controller's kernel arrays
        # now, so that each injection is timed without them (on a cluster each
        # batch task does the same on its worker before its step 0)
        tk, ta = warmup.prepare([art])
        warm_s = {"kernels": tk, "controller": ta, "total": tk + ta}
    if batch_size:
        tr = _batched(art, spec, path, X0, batch_size, seed, steps, disturbance, injections,
                      substeps, measurement_noise, workers, scheduler, client, trajectories)
        if persist:
            for ij in tr.injections:
                persist_cb(ij, None)
    else:
        tr = _simulate(art, spec, X0, steps=steps, disturbance=disturbance, seed=seed,
                       injections=injections, substeps=substeps,
                       on_injection=persist_cb if persist else None,
                       measurement=measurement_noise, record=bool(trajectories))
    inj = [{"step": i.step, "mode": i.mode, "latency_ms": 1000 * i.latency_s,
            **{k: i.report[k] for k in ("obstacle_cells", "newly_forbidden", "switched",
                                         "lost_symbol")}}
           for i in tr.injections if i.latency_s is not None]
    if single:
        d = {"steps": int(tr.steps[0]), "outcome": tr.outcome[0], "cost": float(tr.cost[0]),
             "value_bound": float(tr.bound[0]), "insertions": inj}
        if art.safety:  # no target, no cost: whether it stayed safe
            d = {"objective": "safety", "steps": d["steps"], "outcome": d["outcome"],
                 "stayed_safe": d["outcome"] == "safe",
                 "input_switches": int(tr.switches[0]), "insertions": inj}
    else:
        d = dict(summary(tr), insertions=inj)
    if warm_s is not None:
        d["warm_up_s"] = warm_s
    return Simulation(tr, art, spec.tau, not single, Report(d))


def _batched(art, spec, path, X0, batch_size, seed, steps, disturbance, injections, substeps,
             measurement, workers, scheduler, client, record=True):
    """Monte Carlo in batches (each with its own seed), in this process or on a
    Dask cluster: one Trajectories, batches in order."""
    import contextlib
    import copy

    from .simulation import batches, concat
    from .simulation import simulate as _simulate

    parts = batches(X0, batch_size, seed)
    if workers is None and scheduler is None and client is None:
        # every batch starts from the controller as loaded (an injection
        # patches the controller it runs on, in memory)
        trs = [_simulate(copy.deepcopy(art) if injections else art, spec, x, steps=steps,
                         disturbance=disturbance, seed=sd, injections=copy.deepcopy(injections),
                         substeps=substeps, measurement=measurement, record=record)
               for x, sd in parts]
        return concat(trs)
    from .distributed import cluster, simulate_batches

    ctx = (contextlib.nullcontext(client) if client is not None
           else cluster(workers=workers, scheduler=scheduler))
    with ctx as c:
        trs = simulate_batches(c, path, parts, steps, disturbance, injections, substeps,
                               measurement, record=record)
    return concat(trs)


# ------------------------------------------------------------------ missions
def _named(controllers, what):
    """name -> Controller from a mapping name -> Controller or path."""
    if not isinstance(controllers, Mapping):
        raise InputError(f"{what}: expected a mapping name -> Controller (or controller file)")
    if not controllers:
        raise InputError(f"{what}: no controllers given")
    return {str(n): _controller(c) for n, c in controllers.items()}


class Recognition:
    """The result of :func:`recognize`.

    Attributes
    ----------
    names : tuple of str
        The candidates, in the order given.
    steps : list of dict
        One per observation row, as ``symctl recognize`` prints them
        (``index``, ``t``, ``observed``, ``restarted``, ``consistent``,
        ``posterior``, ``inferred``, ``distance``).
    report : Report
        The final line: ``inferred``, ``stable_from_index``, ``restarts``,
        ``observations``, ``final`` (true).
    inferred : str or None
        The inference at the last row.
    observed : ndarray (T,), bool
        False for a gap row.
    posterior : ndarray (T, K), float64
        The posterior over the ``K`` candidates per row.
    consistent : ndarray (T, K), bool
        Whether each candidate is still consistent with the observations.
    distance : ndarray (T, K), float64
        Distance of the observation to each candidate's virtual trajectory
        (``inf`` for a candidate that cannot start there, ``nan`` on gaps).
    """

    def __init__(self, names, steps, final):
        self.names = tuple(names)
        self.steps = steps
        self.report = Report(dict(final, final=True))
        self.inferred = final["inferred"]
        K = len(self.names)
        T = len(steps)
        self.observed = np.array([s["observed"] for s in steps], dtype=bool)
        self.posterior = np.zeros((T, K))
        self.consistent = np.zeros((T, K), dtype=bool)
        self.distance = np.full((T, K), np.nan)
        for i, s in enumerate(steps):
            for k, n in enumerate(self.names):
                self.posterior[i, k] = s["posterior"].get(n, 0.0)
                self.consistent[i, k] = n in s["consistent"]
                if n in s["distance"]:
                    v = s["distance"][n]
                    self.distance[i, k] = np.inf if v is None else v

    def __repr__(self):
        return (f"<symctl.Recognition: {len(self.steps)} rows, inferred {self.inferred!r}, "
                f"stable from row {self.report['stable_from_index']}>")


def recognize(candidates, observations, *, times=None, kappa=None, beta=None, horizon=600):
    """Plan recognition (``symctl recognize``): which candidate controller
    (target) an observed agent follows.

    Parameters
    ----------
    candidates : mapping name -> Controller or path
        One reach-avoid grid controller per candidate target, all on one
        grid.
    observations : array_like (T, d), or str / os.PathLike
        The observed states, ``nan`` rows (or ``nan`` entries) are gaps; or
        a CSV file (or CSV text, a string with a newline) with a header
        naming the states and optionally ``t``, as ``symctl simulate``
        writes it.
    times : array_like (T,), optional
        The instants of the rows (only reported back); from the CSV's ``t``.
    kappa : float, optional
        Consistency threshold: the largest accepted distance between an
        observation and a candidate's virtual trajectory (default 0.15).
    beta : float, optional
        Rationality of the cost-difference posterior (default 1).
    horizon : int
        Length of the virtual trajectories, in steps.

    Returns
    -------
    Recognition
    """
    import math

    from .recognition import BETA, KAPPA
    from .recognition import recognize as _recognize
    from .userinput import read_observations, read_text

    kappa = KAPPA if kappa is None else float(kappa)
    beta = BETA if beta is None else float(beta)
    if not math.isfinite(kappa) or kappa <= 0:
        raise InputError(f"kappa must be a positive number, got {kappa}")
    if not math.isfinite(beta) or beta < 0:
        raise InputError(f"beta must be a number >= 0, got {beta}")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InputError(f"horizon must be an integer >= 1, got {horizon!r}")
    named = _named(candidates, "candidates")
    first = next(iter(named.values()))
    state_names = list(first.state_names)
    if isinstance(observations, (str, os.PathLike)):
        s = os.fspath(observations)
        if "\n" in s:
            times_csv, obs = read_observations(s, state_names, "observations")
        else:
            times_csv, obs = read_observations(read_text(s), state_names, s)
        if times is None:
            times = times_csv
    else:
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != len(state_names):
            raise InputError(f"observations: expected an array (T, {len(state_names)}) "
                             f"({', '.join(state_names)}), got shape {obs.shape}")
    if times is not None:
        times = np.asarray(times, dtype=np.float64)
        if times.shape != (obs.shape[0],):
            raise InputError(f"times: expected {obs.shape[0]} instants, got shape {times.shape}")
    arts = {n: c._art for n, c in named.items()}
    specs = {n: load_spec(a.spec_text, source=f"{n} (embedded spec)") for n, a in arts.items()}
    res = _recognize(arts, specs, obs, times, kappa=kappa, beta=beta, horizon=int(horizon))
    return Recognition(list(named), res.steps, res.final())


def plan_mission(controllers, position, remaining, end=None):
    """The order of the remaining targets with the least total cost
    (``symctl mission-plan``; exact Held-Karp, at most 12 targets): the cost
    to a target is its controller's value at the position, from target A
    on to B, B's value at the centroid of A's target cells.

    Parameters
    ----------
    controllers : mapping name -> Controller or path
        One reach-avoid grid controller per target (``end`` included), on
        one grid.
    position : array_like (d,) or str
        The current position (``"0,0,0.05"`` or ``[0, 0, 0.05]``).
    remaining : list of str, or str
        The targets still to visit (a list of names, or ``"A1,A3"``).
    end : str, optional
        The target to finish at (not reordered).

    Returns
    -------
    Report
        ``order`` (names, ``end`` last), ``cost`` (the total; ``inf`` when no
        order has a finite cost) and ``legs`` (``{from, to, cost}`` each,
        the first from ``"position"``): the ``symctl mission-plan --json``
        plan.
    """
    from .mission import plan
    from .userinput import to_state

    named = _named(controllers, "controllers")
    first = next(iter(named.values()))
    x = to_state(position, list(first.state_names), "position")
    if isinstance(remaining, str):
        remaining = [r.strip() for r in remaining.split(",") if r.strip()]
    p = plan({n: c._art for n, c in named.items()}, x, [str(r) for r in remaining], end)
    return Report({"order": p.order, "cost": p.cost,
                   "legs": [{"from": a, "to": b, "cost": c} for a, b, c in p.legs]})


class MissionRun:
    """The result of :func:`run_mission`.

    Attributes
    ----------
    events : list of dict
        The event log (``step``, ``uav``, ``component``, ``event``, details),
        as ``symctl mission-run`` prints it.
    summary : dict
        The summary (``summary.json``).
    report : Report
        The final line ``symctl mission-run`` prints: the summary with
        ``final: true``.
    flown : dict name -> ndarray (T, 3), float64
        The flown trajectory of each UAV.
    predicted : list of dict
        The predicted (virtual) trajectories of the plan recognition.
    """

    def __init__(self, res):
        self.events = res["events"]
        self.summary = res["summary"]
        self.report = Report(dict(res["summary"], final=True))
        self.flown = {n: np.asarray(X, dtype=np.float64) for n, X in res["flown"].items()}
        self.predicted = res["predicted"]

    def save(self, directory):
        """Write ``events.jsonl``, ``flown-<UAV>.csv``, ``predicted.json`` and
        ``summary.json`` into ``directory`` (created if missing), as
        ``symctl mission-run -o DIR`` does."""
        from .outputs import write_all

        d = os.fspath(directory)
        try:
            os.makedirs(d, exist_ok=True)
        except OSError as e:
            raise OutputError(f"cannot write into {d}: {e.strerror or e}") from None

        def events(f):
            for e in self.events:
                f.write(json.dumps(e) + "\n")

        def flown(X):
            return lambda f: np.savetxt(f, X, delimiter=",", header="x,y,z", comments="",
                                        fmt="%.6g")

        # (each file whole, and all renamed only once all are written)
        files = {os.path.join(d, "events.jsonl"): events}
        for name, X in self.flown.items():
            files[os.path.join(d, f"flown-{name}.csv")] = flown(X)
        files[os.path.join(d, "predicted.json")] = lambda f: json.dump(self.predicted, f)
        files[os.path.join(d, "summary.json")] = lambda f: json.dump(self.summary, f, indent=2)
        write_all(files)

    def __repr__(self):
        s = self.summary
        return (f"<symctl.MissionRun: {s.get('steps')} steps, all served: "
                f"{s.get('all_served')}, total cost {s.get('total_cost')}>")


def run_mission(scenario, output_dir=None, *, warm_up=True):
    """Run the two-UAV firefighting scenario of Section V (``symctl
    mission-run``; ``docs/mission.md``).

    Parameters
    ----------
    scenario : str, os.PathLike or mapping
        A scenario YAML file (``specs/mission/firefighting.yaml``), or its
        content as a mapping; its ``controllers`` map names to controller
        files (or to Controllers).
    output_dir : str or os.PathLike, optional
        Also write the run's files there (:meth:`MissionRun.save`).
    warm_up : bool
        Load the insertion kernels and build the controllers' kernel arrays
        before step 0.

    Returns
    -------
    MissionRun
    """
    from .scenario import load_scenario
    from .scenario import run_mission as _run
    from .spec import parse_boxes

    source = os.fspath(scenario) if isinstance(scenario, (str, os.PathLike)) else "scenario"
    sc = load_scenario(scenario, source)
    named = {}
    for name, p in sc["controllers"].items():
        if isinstance(p, Controller):
            named[name] = p._art
            continue
        if not os.path.exists(os.fspath(p)):
            raise InputError(f"{source}: controllers.{name}: {p} does not exist "
                             "(run `make uav-controllers`)")
        named[name] = open_controller(p)._art
    specs = {n: load_spec(a.spec_text, source=f"{n} (embedded spec)") for n, a in named.items()}
    first = next(iter(named.values()))
    dyn = None
    if sc.get("dynamic_obstacle"):
        d = sc["dynamic_obstacle"]
        try:
            (box,) = parse_boxes(d["box"], first.state_names, key="dynamic_obstacle.box",
                                 source=source)
            dyn = {"step": int(d["step"]), "uav": str(d["uav"]), "box": box}
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{source}: dynamic_obstacle needs step, uav and box") from None
    obs = sc.get("observation") or {}
    res = _run(named, specs, sc["uavs"], list(sc["targets"]), sc.get("end", "base"),
               hold=int(sc.get("hold", 4)), steps=int(sc.get("steps", 600)),
               seed=int(sc.get("seed", 1)), noise=float(obs.get("noise", 0.02)),
               drop=float(obs.get("drop", 0.1)), kappa=float(sc.get("kappa", 0.15)),
               dynamic=dyn, initial_plan=sc.get("initial_plan"), warm_up=warm_up)
    run = MissionRun(res)
    if output_dir is not None:
        run.save(output_dir)
    return run
