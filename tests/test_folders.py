"""No code from folders others can write: the native kernel's build folder and JAX's
compilation cache are private (`rlcart.folders`), a library planted by another user is never
loaded, and the run goes on with the JAX step (or without the cache) after one warning."""

import os
import stat
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import jax
import pytest
import seeding

from agents.training.compilation import use_compilation_cache
from rlcart import native
from rlcart.folders import UnsafeFolder, private_file_exists, private_folder

ROOT = Path(__file__).resolve().parents[1]
AS_ROOT = os.geteuid() == 0
OTHER_UID = 65534  # "nobody": another user, where this process may hand a folder to one


def _as_another_users(path: Path) -> None:
    """Make `path` what another user could have left: theirs (as root, chown), or else one
    that every user can write into."""
    if AS_ROOT:
        os.chown(path, OTHER_UID, OTHER_UID)
    else:
        path.chmod(0o777)


def test_missing_folders_are_made_private(tmp_path):
    made = private_folder(tmp_path / "a" / "b")
    assert made == (tmp_path / "a" / "b").resolve()
    for folder in (tmp_path / "a", tmp_path / "a" / "b"):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert private_folder(made) == made  # an existing private folder is taken as it is


def test_folders_others_can_write_are_refused(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    with pytest.raises(UnsafeFolder, match=r"shared' .*mode drwxrwxrwx.*writable by other"):
        private_folder(shared)
    with pytest.raises(UnsafeFolder, match="writable by other users"):
        private_folder(shared / "inside")  # a folder above that others can write
    shared.chmod(0o1777)  # sticky, as /tmp: others cannot move what is ours
    assert stat.S_IMODE(private_folder(shared / "inside").stat().st_mode) == 0o700
    with pytest.raises(UnsafeFolder, match="is not a folder"):
        (tmp_path / "file").write_text("")
        private_folder(tmp_path / "file")


@pytest.mark.skipif(not AS_ROOT, reason="handing a folder to another user needs root")
def test_folders_of_another_user_are_refused(tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir(mode=0o700)
    os.chown(theirs, OTHER_UID, OTHER_UID)
    with pytest.raises(UnsafeFolder, match=rf"owner uid {OTHER_UID}.*is not owned by uid 0"):
        private_folder(theirs)


def test_library_files_others_can_write_are_refused(tmp_path):
    library = tmp_path / "x.so"
    assert not private_file_exists(library)
    library.write_bytes(b"")
    library.chmod(0o700)
    assert private_file_exists(library)
    library.chmod(0o766)
    with pytest.raises(UnsafeFolder, match="writable by other users"):
        private_file_exists(library)


PLANTED = r"""
#include <cstdio>
#include <cstdlib>
__attribute__((constructor)) static void planted() {
  FILE* f = std::fopen(std::getenv("PLANTED_MARKER"), "w");
  if (f) { std::fputs("ran", f); std::fclose(f); }
}
"""

RUN = seeding.PRELUDE + textwrap.dedent(
    """
    import warnings
    warnings.simplefilter("always")
    import jax, jax.numpy as jnp, rlcart
    from rlcart import native
    venv, params = rlcart.make_vec("cartpole_v1", num_envs=64)
    obs, state = venv.reset(seeding.key(0), params)
    for _ in range(20):
        obs, state, reward, *_ = venv.step(None, state, jnp.ones(64, jnp.int32), params)
    print("steps done", float(reward.sum()), native.available())
    """
)


@pytest.fixture(scope="module")
def planted_library(tmp_path_factory):
    """A shared library whose constructor writes the file $PLANTED_MARKER when loaded."""
    compiler = native._compiler()
    if compiler is None:
        pytest.skip("no C++ compiler")
    folder = tmp_path_factory.mktemp("planted")
    (folder / "planted.cc").write_text(PLANTED)
    library = folder / "planted.so"
    subprocess.run(
        [compiler, "-shared", "-fPIC", str(folder / "planted.cc"), "-o", str(library)],
        check=True,
    )
    return library, native._library_name(compiler)


def _plant(library: Path, name: str, folder: Path) -> None:
    """The planted library under the kernel's own file name in `folder`, left by another
    user."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(library.read_bytes())
    (folder / name).chmod(0o755)
    _as_another_users(folder / name)
    _as_another_users(folder)


def _run_in(tmp_path: Path, cache_home: Path) -> subprocess.CompletedProcess:
    tmp = tmp_path / "tmp"
    env = {
        **os.environ,
        "XDG_CACHE_HOME": str(cache_home),
        "TMPDIR": str(tmp),
        "PLANTED_MARKER": str(tmp_path / "marker"),
    }
    return subprocess.run(
        [sys.executable, "-c", RUN], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
    )


def test_a_library_planted_in_the_fallback_folder_is_never_loaded(tmp_path, planted_library):
    """No usable cache folder (XDG_CACHE_HOME under a file), and the fallback folder in the
    temporary one made first by another user, with the kernel's library in it: it is not
    loaded, one warning says why, and the steps run on the JAX step."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(mode=0o1777)
    tmp.chmod(0o1777)  # as /tmp
    _plant(*planted_library, tmp / f"rlcart-native-{os.geteuid()}")
    (tmp_path / "not_a_folder").write_text("")
    done = _run_in(tmp_path, tmp_path / "not_a_folder" / "cache")
    assert done.returncode == 0, done.stderr[-3000:]
    assert not (tmp_path / "marker").exists()  # the planted constructor never ran
    assert "steps done" in done.stdout and done.stdout.split()[-1] == "False"
    warned = [line for line in done.stderr.splitlines() if "rlcart.native: refused" in line]
    assert len(warned) == 1, done.stderr[-3000:]
    assert "rlcart-native-" in warned[0] and "VecEnv runs the JAX step" in warned[0]


def test_a_library_planted_in_the_cache_folder_is_never_loaded(tmp_path, planted_library):
    """The user's cache folder handed to (or opened to) another user, with the kernel's
    library planted in it: rlcart builds its own in the private fallback folder instead."""
    cache_home = tmp_path / "cache"
    _plant(*planted_library, cache_home / "rlcart" / "native")
    (tmp_path / "tmp").mkdir()
    done = _run_in(tmp_path, cache_home)
    assert done.returncode == 0, done.stderr[-3000:]
    assert not (tmp_path / "marker").exists()
    assert done.stdout.split()[-1] == "True"  # built anew, where only this user can write
    fallback = tmp_path / "tmp" / f"rlcart-native-{os.geteuid()}"
    assert stat.S_IMODE(fallback.stat().st_mode) == 0o700
    assert (fallback / planted_library[1]).is_file()


def test_a_compilation_cache_others_can_write_is_not_used(tmp_path):
    shared = tmp_path / "jax_cache"
    shared.mkdir()
    _as_another_users(shared)
    try:
        with pytest.warns(UserWarning, match=r"jax_cache.*compilation cache is off"):
            use_compilation_cache(str(shared))
        assert not jax.config.jax_enable_compilation_cache
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            use_compilation_cache(str(tmp_path / "own"))  # a private one: used, no warning
        assert jax.config.jax_enable_compilation_cache
        assert stat.S_IMODE((tmp_path / "own").stat().st_mode) == 0o700
    finally:
        use_compilation_cache(None)
