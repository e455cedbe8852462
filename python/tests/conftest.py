"""Shared helpers: the `fibernet` command line the records are compared with.

The binary is $FIBERNET_BIN, else target/release/fibernet of the repository (built by
`cargo build --release` or `cargo test --release`). With FIBERNET_BIN set, a missing binary is
an error; without it, the comparisons with the command line are skipped.
"""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _binary():
    given = os.environ.get("FIBERNET_BIN")
    if given:
        if not Path(given).is_file():
            raise RuntimeError(f"FIBERNET_BIN={given} is not a file")
        return given
    for d in [os.environ.get("CARGO_TARGET_DIR"), ROOT / "target"]:
        if d and (Path(d) / "release" / "fibernet").is_file():
            return str(Path(d) / "release" / "fibernet")
    return None


@pytest.fixture(scope="session")
def cli():
    """Runs the command line; returns its stdout (raises on a non-zero exit)."""
    exe = _binary()
    if exe is None:
        pytest.skip("no fibernet binary: build it with `cargo build --release` or set FIBERNET_BIN")

    def call(*args):
        out = subprocess.run(
            [exe, *map(str, args)],
            capture_output=True,
            text=True,
            env={**os.environ, "FIBERNET_BACKEND_NOTICE": "0"},
        )
        assert out.returncode == 0, f"fibernet {' '.join(map(str, args))}: {out.stderr}"
        return out.stdout

    return call


def flags(**kw):
    """Keyword arguments as `fibernet run` flags (`max_iter` is `--max-iter`)."""
    out = []
    for k, v in kw.items():
        flag = "--" + k.replace("_", "-")
        if v is True:
            out.append(flag)
        else:
            out += [flag, str(v)]
    return out


def without_wall(rec):
    return {k: v for k, v in rec.items() if k != "wall_s"}


def cli_record(cli, *args):
    return json.loads(cli(*args))
