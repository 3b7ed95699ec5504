"""imulog.cli: the ``imulog`` command."""

import os

# imulog's numeric work is elementwise over long arrays and small (n, 3) @ (3, 3) products, where
# OpenBLAS threads only spin: measured 0.2 s of CPU wasted per drive-hour, no faster wall time,
# and the spare core is what ``imulog process -j 2`` needs. Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
