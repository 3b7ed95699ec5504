"""Mutation check: does the test suite catch one-line bugs in the pipeline's stages and the reader?

    python -m benchmarks.mutants                  # every mutant, against the working tree
    python -m benchmarks.mutants --list           # the mutants only, nothing run
    python -m benchmarks.mutants -k zupt -k odo   # the mutants whose name contains a word
    python -m benchmarks.mutants --rev HEAD~3     # the sources and tests of a commit
    python -m benchmarks.mutants --tests-rev REV  # today's sources against the tests of REV

Each mutant is one deliberate bug: a line of a source file with one small change (a sign, a
formula, a dropped argument, a check left out), written as the exact text it replaces, so a
mutant whose line has changed since is reported ``stale`` and not counted. For each, the script
applies it to a private copy of the repository, runs the test files that are meant to catch it,
and counts it ``killed`` when they fail (or time out) and ``survived`` when they pass. The score
is killed / tried.

The working tree is never written. The copy lives in a temporary folder (the tracked and
untracked files of the working tree, or ``git archive`` of ``--rev``), beside a link to the
shared data, and the tests run there with ``PYTHONPATH`` pointing at a small shim package
``imulog`` whose subpackages are links to the copy's folders (the same mapping as pyproject's
``[tool.setuptools.package-dir]``), so other work in the repository, and other test runs, see
nothing. Each mutant is undone in the copy after its run, and the copy checked to be back to its
original bytes before the next one.

Before the mutants, the selected test files run once on the unmutated copy: a file that fails
there cannot tell anything, and the run stops. For every killed mutant the failing tests are
listed; ``[real data only]`` marks a mutant caught by nothing but a real-data test
(``test_realdata_*``), which the issue that introduced this script (#18) counts as not caught by
an honest oracle.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: pyproject's [tool.setuptools.package-dir]: imulog.<name> -> folder.
PACKAGES = {
    "schemas": "schemas",
    "recorder": "recorder",
    "pipeline": "pipeline",
    "viewers": "viewers",
    "cli": "cli",
}
#: Seconds one mutant's tests may take before it counts as killed (a mutant that hangs).
TIMEOUT_S = 600

# Test files by the part of the code they are meant to guard.
STAGES = [
    "tests/test_pipeline_stages.py",
    "tests/test_pipeline_simulated.py",
]
CALIBRATION = [*STAGES, "tests/test_import_multiposition.py", "tests/test_realdata_imu_tk.py"]
DRIVES = [
    *STAGES,
    "tests/test_pipeline_outputs.py",
    "tests/test_realdata_vehsense.py",
    "tests/test_realdata_comma2k19.py",
]
READER = [
    "tests/test_schemas_roundtrip.py",
    "tests/test_schemas_damaged.py",
    "tests/test_schemas_damaged_exact.py",
    "tests/test_schemas_interop.py",
    "tests/test_fuzz_reader.py",
    "tests/test_recover.py",
]


@dataclass(frozen=True)
class Mutant:
    """``old`` (exact text, once in ``path``) replaced by ``new``; ``tests`` should catch it."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    bug: str


def _m(name: str, path: str, old: str, new: str, tests: list[str], bug: str) -> Mutant:
    return Mutant(name, path, old, new, tuple(tests), bug)


# fmt: off
MUTANTS = [
    # --- the table of issue 18 -------------------------------------------------------------
    _m("tedaldi-azy-sign", "pipeline/multiposition.py",
       "[[1.0, -a_yz, a_zy], [0.0, 1.0, -a_zx]", "[[1.0, -a_yz, -a_zy], [0.0, 1.0, -a_zx]",
       CALIBRATION, "Tedaldi misalignment alpha_zy sign flipped"),
    _m("odometer-first-outside", "pipeline/compare.py",
       "first = inside[0] if len(inside) else 0", "first = 0",
       DRIVES, "the odometer's first reading taken even when it lies before the first IMU frame"),
    _m("rest-ignores-resolution", "pipeline/static.py",
       "threshold = max(params.max_rest_speed, res_max)", "threshold = params.max_rest_speed",
       DRIVES, "the reference rest mask ignores the reference's resolution"),
    _m("static-threshold-doubled", "pipeline/static.py",
       "mask &= var <= params.factor * max(floor, rounding)",
       "mask &= var <= 2 * params.factor * max(floor, rounding)",
       DRIVES, "the static threshold doubled"),
    _m("min-duration-ignored", "pipeline/static.py",
       "/ 1e9 >= min_duration_s", "/ 1e9 >= 0.0",
       DRIVES, "min_duration_s ignored"),
    _m("reader-drops-last-chunk", "schemas/mcap_walk.py",
       "self._group.unindexed.add(len(self._group) - 1)",
       "self._group.heads[-1] = self._group.heads[-1]._replace(crc=self._group.heads[-1].crc ^ 1)",
       READER, "the reader drops the last complete chunk of a truncated file"),
    _m("speed-value-resolution-swapped", "schemas/cdr.py",
       'value, resolution = p.get("dd")', 'resolution, value = p.get("dd")',
       READER, "SpeedReading value/resolution swapped in decode"),
    _m("scale-factor-sign", "pipeline/correct.py",
       "return (f - bias) / (1.0 + sf), kind", "return (f - bias) / (1.0 - sf), kind",
       DRIVES, "scale factor applied as /(1 - SF)"),
    _m("zupt-one-sample-late", "pipeline/integrate.py",
       "        zero = np.asarray(static, dtype=bool)\n",
       "        zero = np.r_[False, np.asarray(static, dtype=bool)[:-1]]\n",
       DRIVES, "ZUPT flags one sample late"),
    _m("odometer-resolution-dropped", "pipeline/compare.py",
       "d.stamp_ns, ref, d.resolution, est)", "d.stamp_ns, ref, 0.0 * d.resolution, est)",
       DRIVES, "odometer resolution dropped in compare"),
    # --- more over the stages --------------------------------------------------------------
    _m("bias-eq3-misprint", "pipeline/estimate.py",
       "rows[cols.BIAS].append((up[i] + down[i]) / 2)",
       "rows[cols.BIAS].append((up[i] - down[i]) / 2)",
       CALIBRATION, "the paper's misprinted eq. 3: bias = (E1 - E2)/2"),
    _m("sf-without-minus-one", "pipeline/estimate.py",
       "(up[i] - down[i]) / (2 * g) - 1)", "(up[i] - down[i]) / (2 * g))",
       CALIBRATION, "eq. 4 without the - 1"),
    _m("gravity-eq5-misprint", "schemas/earth.py",
       "0.0000058 * np.sin(2 * phi) ** 2", "0.0000058 * np.sin(phi) ** 2",
       CALIBRATION, "the paper's misprinted eq. 5: sin^2(phi) twice"),
    _m("gravity-height-sign", "schemas/earth.py",
       "- 3.086e-6 * h", "+ 3.086e-6 * h",
       CALIBRATION, "free-air correction with the wrong sign"),
    _m("matrix-fit-unweighted", "pipeline/estimate.py",
       "truth[k, axis] = sign * g", "truth[k, axis] = g",
       CALIBRATION, "the 3x3 fit's design matrix ignores down positions"),
    _m("trapezoid-to-rectangle", "pipeline/integrate.py",
       "return dt * (values[1:] + values[:-1]) / 2.0",
       "return dt * values[1:]",
       DRIVES, "eq. 6 integrated with the rectangle rule"),
    _m("zupt-known-start-ignored", "pipeline/integrate.py",
       "anchor_c = np.concatenate(([0.0], anchor_c))",
       "anchor_c = np.concatenate(([anchor_c[0]], anchor_c))",
       DRIVES, "a known initial velocity does not anchor the drift"),
    _m("zupt-drift-held", "pipeline/integrate.py",
       "return np.interp(t, anchor_t, anchor_c)",
       "return anchor_c[np.maximum(np.searchsorted(anchor_t, t, side='right') - 1, 0)]",
       DRIVES, "ZUPT holds the drift of the last stop instead of spreading it to the next"),
    _m("in-run-bias-added", "pipeline/correct.py",
       "    f = f - residual\n", "    f = f + residual\n",
       DRIVES, "in-run residual bias added instead of removed"),
    _m("leveling-rotation-inverse", "pipeline/correct.py",
       "return np.eye(3) + vx + vx @ vx / (1 + c)", "return np.eye(3) - vx + vx @ vx / (1 + c)",
       DRIVES, "the levelling rotation turns the wrong way"),
    _m("gyro-not-rotated", "pipeline/correct.py",
       "w = (w - gyro_bias) @ rotation.T", "w = w - gyro_bias",
       DRIVES, "gyro axes not rotated into the vehicle frame"),
    _m("static-floor-median", "pipeline/static.py",
       "floor = float(np.quantile(var, params.quantile))", "floor = float(np.median(var))",
       DRIVES, "the static noise floor taken as the median"),
    _m("reference-gap-ms", "pipeline/static.py",
       "gap = np.int64(round(max_gap_s * 1e9))", "gap = np.int64(round(max_gap_s * 1e6))",
       DRIVES, "reference_gap_s read as milliseconds"),
    _m("phase-before-first-mark", "pipeline/static.py",
       "np.where(idx >= 0, static[np.maximum(idx, 0)], True)",
       "np.where(idx >= 0, static[np.maximum(idx, 0)], False)",
       DRIVES, "rest ruled out before the first phase mark"),
    _m("compare-error-sign", "pipeline/compare.py",
       "parts[cols.ERROR].append(est - ref)", "parts[cols.ERROR].append(ref - est)",
       DRIVES, "error = reference - estimate"),
    _m("compare-before-imu-span", "pipeline/compare.py",
       "out[(t_query < t[0]) | (t_query > t[-1])] = np.nan", "out[t_query > t[-1]] = np.nan",
       DRIVES, "readings before the IMU span get an estimate"),
    _m("rmse-is-mean-abs", "pipeline/compare.py",
       "np.sqrt(np.mean((est[sel] - ref[sel]) ** 2))", "np.mean(np.abs(est[sel] - ref[sel]))",
       DRIVES, "velocity RMSE computed as the mean absolute error"),
    _m("odometer-figures-outside-span", "pipeline/compare.py",
       "sel = (topic == topics.ODOMETER) & valid", "sel = topic == topics.ODOMETER",
       DRIVES, "the odometer figures use readings outside the IMU span"),
    _m("tedaldi-scale-column", "pipeline/multiposition.py",
       "TK = misalignment_matrix(alpha) * np.asarray(scale, dtype=np.float64).reshape(1, 3)",
       "TK = misalignment_matrix(alpha) * np.asarray(scale, dtype=np.float64).reshape(3, 1)",
       CALIBRATION, "Tedaldi model K T instead of T K"),
    # --- more over the reader --------------------------------------------------------------
    _m("imu-gyro-from-accel", "schemas/reader.py",
       'fixed.b.append(rows["angular_velocity"].copy())',
       'fixed.b.append(rows["linear_acceleration"].copy())',
       READER, "fast path reads the gyro from the accelerometer field"),
    _m("index-channel-unchecked", "schemas/mcap_index.py",
       '& (prefix["channel"] == channel)', '& (prefix["channel"] >= 0)',
       READER, "a message index entry not checked against its record's channel"),
    _m("index-log-time-unchecked", "schemas/mcap_index.py",
       '& (prefix["log_time"] == log)', '& (prefix["log_time"] >= 0)',
       READER, "a message index entry not checked against its record's log time"),
    _m("corrupt-chunk-kept", "schemas/mcap_records.py",
       "if len(records) != usize or (head.crc and zlib.crc32(records) != head.crc):",
       "if len(records) != usize:",
       READER, "a chunk's CRC not checked"),
    _m("duplicate-chunk-kept", "schemas/mcap_walk.py",
       "if head.key in self.seen_chunks:", "if False:",
       READER, "a duplicated chunk read twice"),
    _m("readings-unsorted", "schemas/reader.py",
       'order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")',
       "order = np.arange(len(rows))",
       READER, "low-rate readings left in file order, not sorted by stamp"),
    _m("nanosec-dropped", "schemas/cdr.py",
       'return rows["sec"].astype(np.int64) * 1_000_000_000 + rows["nanosec"].astype(np.int64)',
       'return rows["sec"].astype(np.int64) * 1_000_000_000',
       READER, "the fast path drops the nanoseconds of the stamp"),
    _m("raw-bytes-cut", "schemas/cdr.py",
       "out = bytes(self.data[self.pos : self.pos + n])",
       "out = bytes(self.data[self.pos : self.pos + n])[: max(n - 1, 0)] + bytes(n > 0)",
       READER, "a uint8[] sequence's last byte read as zero"),
    _m("event-label-text-swapped", "schemas/reader.py",
       "return stamp, str(msg.kind), str(msg.label), str(msg.text)",
       "return stamp, str(msg.kind), str(msg.text), str(msg.label)",
       READER, "the reference path swaps an Event's label and text"),
]
# fmt: on


# --- the copy ---------------------------------------------------------------------------------


def _git(*args: str, cwd: Path = REPO) -> bytes:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True).stdout


def make_copy(dest: Path, rev: str | None, tests_rev: str | None) -> None:
    """The repository's files in ``dest``: the working tree's tracked and untracked (not
    ignored) files, or ``rev``'s; with ``tests_rev``, ``tests/`` taken from that commit."""
    dest.mkdir(parents=True)
    if rev is None:
        names = _git("ls-files", "-z", "--cached", "--others", "--exclude-standard").split(b"\0")
        for raw in names:
            if not raw:
                continue
            name = os.fsdecode(raw)
            src = REPO / name
            if not src.is_file():
                continue  # deleted in the working tree
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    else:
        _extract(rev, dest)
    if tests_rev is not None:
        shutil.rmtree(dest / "tests", ignore_errors=True)
        _extract(tests_rev, dest, "tests")


def _extract(rev: str, dest: Path, *paths: str) -> None:
    archive = subprocess.run(
        ["git", "archive", "--format=tar", rev, *paths], cwd=REPO, check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)


def make_shim(shim: Path, copy: Path) -> None:
    """A regular package ``imulog`` in ``shim`` whose subpackages are links into ``copy``.
    On ``PYTHONPATH`` it comes before the editable install's finder (which is appended to
    ``sys.meta_path``), so ``import imulog.schemas`` finds the copy."""
    pkg = shim / "imulog"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""imulog, mapped onto a mutation copy."""\n')
    for name, folder in PACKAGES.items():
        (pkg / name).symlink_to(copy / folder, target_is_directory=True)
    (shim / "imulog_mutants_plugin.py").write_text(PLUGIN)


#: A pytest plugin on the shim's path: hypothesis without shrinking (a failing example is
#: enough to kill a mutant; shrinking it takes minutes), derandomized and without its example
#: database, so that a score does not depend on the run.
PLUGIN = '''"""benchmarks.mutants: hypothesis settings for mutant runs."""
from hypothesis import Phase, settings

settings.register_profile("imulog-mutants", derandomize=True, database=None,
                          phases=(Phase.explicit, Phase.generate))
settings.load_profile("imulog-mutants")
'''


def test_env(shim: Path, copy: Path) -> dict[str, str]:
    shared = Path(os.environ.get("IMULOG_SHARED", REPO.parent / "shared")).resolve()
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(shim), str(copy)]),
        "IMULOG_SHARED": str(shared),
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    env.pop("PYTEST_ADDOPTS", None)
    return env


def check_shim(copy: Path, env: dict[str, str]) -> None:
    code = "import imulog.schemas, imulog.pipeline; print(imulog.schemas.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=copy, env=env, check=True, capture_output=True, text=True
    ).stdout.strip()
    if not Path(out).resolve().is_relative_to(copy.resolve()):
        raise SystemExit(f"mutants: imulog resolves to {out}, not to the copy {copy}")


# --- running ----------------------------------------------------------------------------------


@dataclass
class Outcome:
    mutant: Mutant
    status: str  # killed, survived, stale, timeout
    seconds: float = 0.0
    failed: tuple[str, ...] = ()
    tests: tuple[str, ...] = ()

    @property
    def real_data_only(self) -> bool:
        return bool(self.failed) and all("test_realdata_" in t for t in self.failed)


_FAILED = re.compile(r"^(?:FAILED|ERROR) (\S+)", re.MULTILINE)


def run_tests(
    copy: Path, env: dict[str, str], tests: list[str], timeout: float
) -> tuple[int | None, tuple[str, ...]]:
    """pytest over ``tests`` in the copy: (return code or None on timeout, failing test ids)."""
    cmd = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        "-p",
        "imulog_mutants_plugin",
        "-rfE",
        "--no-header",
        "-o",
        "addopts=",
        *tests,
    ]
    try:
        done = subprocess.run(
            cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return None, ()
    failed = tuple(dict.fromkeys(_FAILED.findall(done.stdout)))
    if done.returncode not in (0, 1) and not failed:
        failed = (f"pytest exit {done.returncode}: {done.stdout.strip()[-300:]}",)
    return done.returncode, failed


def try_mutant(mutant: Mutant, copy: Path, env: dict[str, str], timeout: float) -> Outcome:
    path = copy / mutant.path
    original = path.read_bytes()
    text = original.decode()
    tests = [t for t in mutant.tests if (copy / t).exists()]
    if text.count(mutant.old) != 1 or not tests:
        return Outcome(mutant, "stale")
    start = time.monotonic()
    try:
        path.write_text(text.replace(mutant.old, mutant.new))
        code, failed = run_tests(copy, env, tests, timeout)
    finally:
        path.write_bytes(original)
    if path.read_bytes() != original:  # pragma: no cover - the write above failed
        raise SystemExit(f"mutants: could not restore {path}")
    seconds = time.monotonic() - start
    if code is None:
        return Outcome(mutant, "timeout", seconds, (), tuple(tests))
    return Outcome(mutant, "killed" if code != 0 else "survived", seconds, failed, tuple(tests))


def _short(test_id: str) -> str:
    return test_id.removeprefix("tests/")


def report(outcomes: list[Outcome]) -> str:
    lines = []
    for o in outcomes:
        head = f"{o.status:<9} {o.mutant.name:<32} {o.mutant.path}"
        lines.append(head + (f"  ({o.seconds:.0f} s)" if o.seconds else ""))
        lines.append(f"          {o.mutant.bug}")
        if o.failed:
            shown = ", ".join(_short(t) for t in o.failed[:4])
            more = f" and {len(o.failed) - 4} more" if len(o.failed) > 4 else ""
            flag = "  [real data only]" if o.real_data_only else ""
            lines.append(f"          caught by {shown}{more}{flag}")
    tried = [o for o in outcomes if o.status != "stale"]
    killed = [o for o in tried if o.status in ("killed", "timeout")]
    honest = [o for o in killed if not o.real_data_only]
    stale = len(outcomes) - len(tried)
    lines.append("")
    lines.append(
        f"score: {len(killed)} / {len(tried)} killed"
        + (
            f" ({len(killed) - len(honest)} by real-data tests only)"
            if len(killed) != len(honest)
            else ""
        )
        + (f"; {stale} stale (their line changed: update the mutant)" if stale else "")
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.mutants", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--list", action="store_true", help="list the mutants and stop")
    parser.add_argument(
        "-k",
        dest="words",
        action="append",
        default=[],
        help="only mutants whose name contains WORD (repeatable)",
    )
    parser.add_argument("--rev", help="mutate this commit's files instead of the working tree")
    parser.add_argument("--tests-rev", help="take tests/ from this commit (a 'before' score)")
    parser.add_argument(
        "--timeout",
        type=float,
        default=TIMEOUT_S,
        help="seconds per mutant before it counts as killed",
    )
    parser.add_argument("--keep", action="store_true", help="keep the copy (its path is printed)")
    args = parser.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.words or any(w in m.name for w in args.words)]
    if args.list:
        for m in mutants:
            print(f"{m.name:<32} {m.path:<28} {m.bug}")
        return 0
    root = Path(tempfile.mkdtemp(prefix="imulog-mutants-"))
    try:
        copy, shim = root / "main", root / "shim"
        make_copy(copy, args.rev, args.tests_rev)
        make_shim(shim, copy)
        env = test_env(shim, copy)
        (root / "shared").symlink_to(Path(env["IMULOG_SHARED"]), target_is_directory=True)
        check_shim(copy, env)
        files = sorted({t for m in mutants for t in m.tests if (copy / t).exists()})
        print(f"baseline: {len(files)} test files on the unmutated copy ({copy})", flush=True)
        code, failed = run_tests(copy, env, files, args.timeout * 2)
        if code != 0:
            print("baseline fails, so no mutant can be judged:", *failed, sep="\n  ")
            return 2
        outcomes = []
        for m in mutants:
            outcome = try_mutant(m, copy, env, args.timeout)
            outcomes.append(outcome)
            print(f"{outcome.status:<9} {m.name}  ({outcome.seconds:.0f} s)", flush=True)
        print()
        print(report(outcomes))
        return 0
    finally:
        if args.keep:
            print(f"copy kept in {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
