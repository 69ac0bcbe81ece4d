"""The small periodic scene of :mod:`periodic_app` with faults to inject, for
the reliability tests (tests/test_reliability.py) and
scripts/fault_injection.py.

``--fault KIND`` at step ``--fault-step`` on rank ``--fault-rank`` (every
rank when -1):

- ``exit0``, ``exit3``: ``sys.exit(0)`` / ``sys.exit(3)`` in ``post_step``;
- ``stall``: an endless loop in ``post_step``;
- ``raise``: a ``RuntimeError`` in ``post_step``;
- ``nan-x``: ``post_step`` sets the first particle's x to NaN;
- ``create``: a ``RuntimeError`` in ``create_particles`` (at start-up);
- ``no-property``: the fluid lacks ``arho``, which the equations write
  (an error of the equations' planning, every rank's alike);
- ``options-bug``: a numpy broadcast error (a ``ValueError``, a bug of the
  scene's, not a bad option value) in ``consume_user_options``;
- ``disk-full``: the output files from step ``--fault-step`` on cannot be
  written (reserving their space fails with ENOSPC, as on a full disk);
- ``xdmf-full``: the same for the XDMF series' update (rank 0's).

A negative ``--fault-step`` is a bad option value (``consume_user_options``
raises an ``OptionError``).

``--bad-mass negative|zero|nan`` and ``--z-offset Z`` spoil the particles.
``--hang-restart-read`` makes reading the restart file's metadata never
return while holding the GIL (as libhdf5 does on some damaged files), with a
bound of 1 s on it.
"""

import os
import sys
import time

import numpy as np

from psph.solver.application import OptionError

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from periodic_app import PeriodicShear  # noqa: E402


class FaultyShear(PeriodicShear):
    """The periodic shear wave with injectable faults."""

    def add_user_options(self, group):
        super().add_user_options(group)
        group.add_argument("--fault", default=None)
        group.add_argument("--fault-rank", type=int, default=-1)
        group.add_argument("--fault-step", type=int, default=2)
        group.add_argument("--bad-mass", default=None)
        group.add_argument("--z-offset", type=float, default=0.0)
        group.add_argument("--hang-restart-read", action="store_true")

    def consume_user_options(self):
        if self.options.fault_step < 0:  # a bad option value, as scenes check theirs
            raise OptionError(f"--fault-step must be >= 0, got {self.options.fault_step}")
        if self.options.fault == "options-bug":
            self.offsets = np.zeros(3) + np.ones(2)  # a scene's bug
        if self.options.fault == "disk-full":
            import errno
            import re

            from psph.solver.io import atomic
            real, step = atomic.reserve_space, self.options.fault_step

            def full_disk(tmp, nbytes):
                m = re.search(r"_(\d+)\.hdf5\.tmp-", os.path.basename(tmp))
                if m is not None and int(m.group(1)) >= step:
                    raise OSError(errno.ENOSPC, "No space left on device")
                return real(tmp, nbytes)

            atomic.reserve_space = full_disk
        if self.options.fault == "xdmf-full":
            import errno
            import re

            from psph.solver import io
            real_update, step = io.update_xdmf, self.options.fault_step

            def full_xdmf(dirname, fname, **kw):
                newest = max(int(re.search(r"_(\d+)\.hdf5$", f).group(1))
                             for f in io.get_files(dirname, fname))
                if newest >= step:
                    raise OSError(errno.ENOSPC, "No space left on device")
                return real_update(dirname, fname, **kw)

            io.update_xdmf = full_xdmf
        if self.options.hang_restart_read:
            import ctypes

            from psph.solver import io
            from psph.solver.io import deadline
            deadline.RESTART_HEADER_SECONDS = 1.0
            # a C call that holds the GIL and does not return
            io.file_info = lambda path: ctypes.PyDLL(None).sleep(600)

    def create_particles(self):
        o = self.options
        if o.fault == "create" and o.fault_rank in (-1, self.rank):
            raise RuntimeError(f"injected fault in create_particles on rank {self.rank}")
        (fluid,) = super().create_particles()
        bad = {"negative": -1.0, "zero": 0.0, "nan": float("nan")}
        if self.options.bad_mass:
            fluid.m[3] = bad[self.options.bad_mass]
        if self.options.z_offset:
            fluid.z[:] = self.options.z_offset
        if o.fault == "no-property":
            fluid.remove_property("arho")
        return [fluid]

    def post_step(self, solver):
        o = self.options
        if o.fault is None or solver.iteration != o.fault_step:
            return
        if o.fault_rank >= 0 and self.rank != o.fault_rank:
            return
        if o.fault == "exit0":
            sys.exit(0)
        if o.fault == "exit3":
            sys.exit(3)
        if o.fault == "raise":
            raise RuntimeError("injected fault")
        if o.fault == "stall":
            while True:
                time.sleep(0.05)
        if o.fault == "nan-x":
            self.particles[0].x[0] = np.nan


if __name__ == "__main__":
    FaultyShear(fname="fault").run()
