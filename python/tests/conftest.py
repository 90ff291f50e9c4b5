"""Shared helpers: a numpy PLY reader (binary little-endian or ascii) and paths."""

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MNI = ROOT / "data" / "cache" / "mni152_t1_197x233x189_u8.nii.gz"

_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1",
              "char": "i1", "int8": "i1", "ushort": "<u2", "short": "<i2", "uint": "<u4",
              "int": "<i4", "int32": "<i4", "uint32": "<u4"}


def read_ply(path):
    """The vertex element of a PLY file as a numpy structured array."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    fmt, count, props, in_vertex = None, 0, [], False
    for line in header:
        w = line.split()
        if w[:1] == ["format"]:
            fmt = w[1]
        elif w[:1] == ["element"]:
            in_vertex = w[1] == "vertex"
            if in_vertex:
                count = int(w[2])
        elif w[:1] == ["property"] and in_vertex:
            props.append((w[2], _PLY_TYPES[w[1]]))
    dtype = np.dtype(props)
    if fmt == "ascii":
        rows = data[end:].decode("ascii").split("\n")[:count]
        table = np.array([[float(x) for x in r.split()] for r in rows])
        out = np.zeros(count, dtype)
        for i, (name, _) in enumerate(props):
            out[name] = table[:, i]
        return out
    assert fmt == "binary_little_endian", fmt
    return np.frombuffer(data, dtype, count, offset=end)


def xyz(v, names=("x", "y", "z")):
    return np.stack([v[n] for n in names], axis=1)


@pytest.fixture(scope="session")
def cli():
    """The command line binary (PSS_CLI, else target/release/pss): the
    comparison needs it built from the same source as the module."""
    path = Path(os.environ.get("PSS_CLI", ROOT / "target" / "release" / "pss"))
    assert path.is_file(), f"{path}: build the command line first (cargo build --release -p pss-cli) or set PSS_CLI"
    return path


@pytest.fixture(scope="session")
def mni():
    assert MNI.is_file(), f"{MNI}: run data/fetch.sh mni"
    return MNI
