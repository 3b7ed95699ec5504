"""imulog.pipeline: the staged batch transforms from a recorded session to velocity and distance.

Conventions, fixed here once for every stage:

- **Frame.** Vectors are in the sensor frame as recorded; after ``correct`` (calibration and the
  optional mounting alignment) they are in the vehicle frame: x forward, y left, z up. An axis that
  points up reads +g (specific force), so a level sensor at rest reads ``(0, 0, +g)``.
- **Units.** SI everywhere: specific force and acceleration in m/s^2, angular rate in rad/s,
  velocity in m/s, distance in m, gravity in m/s^2, angles in degrees only where a column name says
  so (``*_deg``). Scale factors are dimensionless (``out = (1 + SF) a + bias``).
- **Time base.** ``stamp_ns``: int64 nanoseconds since the Unix epoch, UTC. ``time_s``: float64
  seconds since the first IMU sample of the session, for plotting.
- **Shapes.** Per-sample vectors are ``float64 (n, 3)``; per-sample scalars ``(n,)``.

Stages are pure functions from numpy arrays (or a ``pyarrow.Table``) and parameters to a
``pyarrow.Table`` whose columns are defined once in :mod:`imulog.pipeline.columns`:

1. :mod:`~imulog.pipeline.static` - static-interval detector;
2. :mod:`~imulog.pipeline.estimate` - six-position calibration (bias, scale factor, 3x3 matrix) and
   the in-run bias of a drive;
3. :mod:`~imulog.pipeline.correct` - calibration and mounting alignment;
4. :mod:`~imulog.pipeline.integrate` - velocity and distance (``paper`` or ``zupt``), or the
   strapdown smoother (``ins``: :mod:`~imulog.pipeline.strapdown`, :mod:`~imulog.pipeline.ins`,
   :mod:`~imulog.pipeline.rts`);
5. :mod:`~imulog.pipeline.compare` - against every reference reading, and
   :mod:`~imulog.pipeline.segments` - each drive between two stops.

:func:`~imulog.pipeline.drive.process_drive` runs them on one drive as named steps;
:mod:`~imulog.pipeline.runner` composes them over a folder of sessions, adds the provenance and
writes Parquet (:mod:`~imulog.pipeline.parquet_io`). The pipeline imports only :mod:`imulog.schemas`.

Plain data, with no numpy or pyarrow, so the command line can use them before it loads the rest:
:mod:`~imulog.pipeline.params` (the processing parameters), :mod:`~imulog.pipeline.names` (the
column names), :mod:`~imulog.pipeline.report` (what a run did),
:mod:`~imulog.pipeline.discover` (the sessions below a folder) and
:mod:`~imulog.pipeline.freshness` (what is up to date; its answer for a whole run, from the
record that lets an unchanged re-run do nothing, loads neither).
"""
