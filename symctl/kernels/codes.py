"""Constants shared by the kernels and the Python code that calls them, in a
module of their own that imports nothing: a client of a Dask cluster (which
only plans, schedules and writes) and a process on the ahead-of-time
compiled kernels (:mod:`symctl.kernels.compiled`) never import numba.
"""

#: The kind of a system tuple (:mod:`symctl.kernels.boxes`, first entry).
BOX = 0
CSR = 1

# Cell codes of a block's window (uint8): a halo cell of the block's s-th
# sender has the code HALO + s.
OBSTACLE = 0
TARGET = 1
INNER = 2
EDGE = 3
HALO = 4

#: ``stats`` entries (int64) accumulated by the round kernels.
ST_POPS, ST_LATE, ST_WORK, ST_SCAN, ST_HALO_LATE, ST_IMPROVE_LATE, ST_HALO = range(7)
N_STATS = 7
