"""Shared pytest set-up: one thread for torch and BLAS on this small machine, and a
fault handler that outlives pytest's."""

import faulthandler
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

# pytest's own fault handler is switched off when the session ends, so a crash in native
# code (torch, PyBullet, Ray) during interpreter exit ends the run with status 139 and no
# trace; pytest turns this one back on when it unconfigures, so such a crash names its
# threads' Python frames in the log.
faulthandler.enable()
