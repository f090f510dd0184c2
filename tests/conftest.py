"""Shared test setup: JAX's persistent compilation cache, so re-runs reuse compiled programs
(set ZONE_JAX_CACHE to move the cache). The tests cache every program, however quickly it
compiles: the suite compiles thousands of small ones, which the command line's threshold leaves
out.

A worker's compiled programs are let go when it holds half the memory maps the kernel allows. A
loaded program holds about 150 memory maps (a single operation's, about 5), and a test worker that
kept every program it met reached the kernel's limit
(vm.max_map_count, 65,530): LLVM then could not allocate a program's code and the worker died
("Unable to allocate section memory", an abort or a segmentation fault).

The default tier (``-m 'not slow'``, the ``addopts``) compiles with ``TEST_XLA_FLAGS``: LLVM's
optimisation level 0, XLA's older loop emitters for fused operations, and machine code for SSE4.2
at most, not XLA's defaults. XLA optimises the same programs the same way (PAIRED's tiny update
is the same optimised HLO, line for line, under these flags and under level 1); only their machine
code is emitted differently, in about a fifth of the defaults' time (that update: 2.6 s against
4.9 s at level 1 with the older emitters, measured together; at a slower moment level 0 took
3.0 s and XLA's defaults 15.9 s), running somewhat slower, with floats that may differ from a
user's build in the last bits. The checks against numbers a user's build recorded (the golden
files, a checkpoint from before the move) therefore compare within ``TEST_FLAGS_TOLERANCE``
there (the ``recorded_numbers`` fixture), and bit for bit in every other selection
(``-m slow``, ``-m ''``) or with ``ZONE_TEST_XLA=production``, which compile as users do, on the
machine that recorded them (``tests/golden.py: machine``; another CPU moves the last bits too,
and compares within the same tolerance). Level 0 emitting AVX, AVX2 or AVX-512 code turns SAC's
parameters NaN on the point mass (Goal GAN's run there, its report's runs) where level 0 for
SSE4.2, level 1 and the defaults do not, and JAX's ``debug_nans`` finds no NaN when the same
program runs op by op: a compiler fault, so the tier's code stops at SSE4.2. Where this JAX does
not know the flags, the tier compiles as users do."""

import contextlib
import gc
import io
import os
import subprocess
import sys

import jax
import pytest

from zone import enable_compilation_cache

# The tests' own `zone` processes (a run killed and resumed, the command line's checks) cache
# every program too: their tiny runs are hundreds of small programs each.
os.environ.setdefault("ZONE_JAX_CACHE_MIN_SECONDS", "0")
enable_compilation_cache()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

TEST_XLA_FLAGS = ("--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false "
                  "--xla_cpu_max_isa=SSE4_2")
DEFAULT_TIER = "not slow"
# What the user set, kept before the default tier adds its flags (the workers inherit both).
os.environ.setdefault("ZONE_USERS_XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))


def compiles_as_users_do(config) -> bool:
    """Whether this selection compiles with the user's XLA flags alone (anything but the default
    tier, or ``ZONE_TEST_XLA=production``, or a JAX that does not know ``TEST_XLA_FLAGS``)."""
    return (config.getoption("markexpr") != DEFAULT_TIER
            or os.environ.get("ZONE_TEST_XLA") == "production"
            or not flags_are_known())


def flags_are_known() -> bool:
    """Whether this JAX accepts ``TEST_XLA_FLAGS`` (XLA aborts a process on a flag it does not
    know): asked once, of a process of its own, and the answer passed on to the workers."""
    if "ZONE_TEST_XLA_FLAGS_KNOWN" not in os.environ:
        probe = subprocess.run([sys.executable, "-c", "import jax.numpy as jnp; jnp.zeros(1) + 1"],
                               env={**os.environ, "XLA_FLAGS": TEST_XLA_FLAGS},
                               capture_output=True)
        os.environ["ZONE_TEST_XLA_FLAGS_KNOWN"] = str(int(probe.returncode == 0))
    return os.environ["ZONE_TEST_XLA_FLAGS_KNOWN"] == "1"


def pytest_configure(config):
    if not compiles_as_users_do(config):
        # Read when JAX first starts its backend, after this; the tests' own processes inherit it.
        os.environ["XLA_FLAGS"] = f"{os.environ['ZONE_USERS_XLA_FLAGS']} {TEST_XLA_FLAGS}".strip()


# How far the test flags move a recorded run's metrics: on the default golden runs, at most 0.28
# of this tolerance (3.1e-6 absolute on an entropy of 3.2, 2.8e-6 on a policy loss near 0,
# relative 9e-5 on a loss of 0.004: within the absolute term), on an AVX2 machine other than
# the recording one, where the flags and the CPU move them together.
# Another CPU moves them as little (XLA compiles for the host's instruction set and caches:
# relative 2e-7 on the first update's gradient norm, on a machine with AVX-512 against the
# recording one), and the same tolerance serves there.
TEST_FLAGS_TOLERANCE = {"rtol": 1e-4, "atol": 1e-5}


@pytest.fixture
def recorded_numbers(request):
    """How to compare metrics with those a user's build recorded: ``{}`` (bit for bit) where
    this selection compiles as users do on the machine that recorded them (the test module's
    ``RECORDING_MACHINE`` file, ``golden.recorded_on_this_machine``), else
    ``TEST_FLAGS_TOLERANCE``."""
    from golden import recorded_on_this_machine
    bit_for_bit = (compiles_as_users_do(request.config)
                   and recorded_on_this_machine(request.module.RECORDING_MACHINE))
    return {} if bit_for_bit else TEST_FLAGS_TOLERANCE


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory):
    """A finished ``zone train`` run of ``variants.TINY_FLAGS`` (200 updates), made once and
    shared by the files that read it (the driver's and the run-safety checks, one worker's:
    ``SAME_GROUP``): tests copy it before they change it. It runs in the worker's process
    (``cli.main``, as the ``zone`` script calls it), so the tests that train the same config
    after it reuse its compiled programs; the tests of a ``zone`` process start their own."""
    import zone.cli as cli
    from variants import TINY_FLAGS
    run_dir = tmp_path_factory.mktemp("runs") / "reference"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(["train", *TINY_FLAGS, "--run-dir", str(run_dir)])
    assert status == 0, err.getvalue()
    return run_dir


def memory_maps() -> int | None:
    """How many memory maps this process holds (Linux; None where ``/proc`` does not say)."""
    try:
        with open("/proc/self/maps", "rb") as maps:
            return sum(1 for _ in maps)
    except OSError:
        return None


def map_limit() -> int:
    """The kernel's limit on a process's memory maps (``vm.max_map_count``)."""
    try:
        with open("/proc/sys/vm/max_map_count") as limit:
            return int(limit.read())
    except (OSError, ValueError):
        return DEFAULT_MAP_LIMIT


# Linux's default vm.max_map_count, where the kernel does not say.
DEFAULT_MAP_LIMIT = 65_530
# Compiled programs are let go once the worker holds half the maps it may: a test adds far fewer
# (a whole resume matrix case lets its own go), and until then every test reuses the programs of
# the tests before it. Letting them go after every file instead cost each file the eager
# operations of a curriculum's initialisation again, lowered and fetched from the cache anew.
RELEASE_AT = map_limit() // 2


@pytest.fixture(autouse=True)
def release_compiled_programs():
    yield
    maps = memory_maps()
    if maps is None or maps > RELEASE_AT:
        # Imported here, not above: zone's modules are imported after pytest_configure.
        from zone.run.train import forget_programs
        forget_programs()
        jax.clear_caches()
        gc.collect()


# Files of the checks every variant gets (``tests/variants.py``): a variant's tests in any of them
# run on one worker, one after another, so that its program compiles once and the others load it
# from the compilation cache (the golden run, the resume matrix's, the state's round trip and
# the checkpoint from before the move compile the same chunk). Each variant is its own group; their tests without a variant
# spread.
VARIANT_FILES = {"test_resume_every_loop.py", "test_seed_independence.py",
                 "test_golden_metrics.py", "test_state_round_trip.py",
                 "test_checkpoints_before_the_move.py"}
# Files, or tests (``file::name``), whose cases share nothing but the compilation cache (no module
# or session fixture): they spread over the workers one by one (the docs' blocks are separate
# processes). Every other file's tests run on one worker, so that its module fixtures are computed
# once (``--dist loadgroup``, each file its own group).
SPREAD = {"test_ant_curriculum.py", "test_docs.py::test_the_block_runs"}
# Files that read one session fixture (``reference_run``), or train the same tiny runs (the
# sweep's ``test_sweep.TINY``, the point mass's PAIRED runs), run as one group: a single worker
# makes the fixture, or compiles the runs' programs once.
SAME_GROUP = {"test_run_safety.py": "test_training.py", "test_study_logs.py": "test_sweep.py",
              "test_report.py": "test_sweep.py", "test_domain_report.py": "test_domain_curriculum.py"}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Marks ``tiers.MOVED`` slow (before ``-m`` selects), and refuses an entry of a collected
    file that names no test: a renamed test must not fall out of both tiers' bookkeeping. Puts
    each test outside ``SPREAD`` in its worker group: its variant's in ``VARIANT_FILES``, else
    its file's (or the file's it shares a fixture with, ``SAME_GROUP``)."""
    from tiers import MOVED
    files, matched = set(), set()
    for item in items:
        nodeid = item.nodeid.removeprefix("tests/")
        file = nodeid.split("::", 1)[0]
        files.add(file)
        base = nodeid.split("[", 1)[0]
        variant = getattr(item, "callspec", None) and item.callspec.params.get("variant")
        if file in VARIANT_FILES and variant is not None:
            item.add_marker(pytest.mark.xdist_group(f"variant {variant.id}"))
        elif not {file, base} & (SPREAD | VARIANT_FILES):
            item.add_marker(pytest.mark.xdist_group(SAME_GROUP.get(file, file)))
        for key in (nodeid, base):
            if key in MOVED:
                item.add_marker(pytest.mark.slow)
                matched.add(key)
    whole_files = not config.getoption("keyword") and all("::" not in a for a in config.args)
    stale = [key for key in MOVED
             if whole_files and key.split("::", 1)[0] in files and key not in matched]
    if stale:
        raise pytest.UsageError(f"tests/tiers.py names tests that do not exist: {stale}")
