"""The real server on a random port with a fresh database (not a mock), and label-bots.

The binaries come from RLHF_SERVER_BIN and RLHF_LABEL_BOT_BIN (scripts/test_python.sh sets
them), else from the checkout's target/debug/. Server logs are printed only when TEST_LOG is
set, as the Rust tests do.
"""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from rlhf_client import Client

REPO = Path(__file__).resolve().parents[3]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))


def _binary(env: str, name: str) -> str:
    path = os.environ.get(env) or str(TARGET / "debug" / name)
    if not os.path.exists(path):
        pytest.exit(f"{path} is missing: build it (cargo build -p server -p trainer --bins) or set {env}", 2)
    return path


@dataclass
class Server:
    url: str
    admin_token: str

    def admin(self, **kwargs) -> Client:
        return Client(self.url, self.admin_token, **kwargs)


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("server")
    token = "adm_" + secrets.token_hex(16)
    out = open(folder / "stdout", "w+")
    err = None if os.environ.get("TEST_LOG") else subprocess.DEVNULL
    proc = subprocess.Popen(
        [_binary("RLHF_SERVER_BIN", "server"), "--bind", "127.0.0.1:0",
         "--database-url", f"sqlite://{folder}/db/rlhf.db", "--admin-token", token],
        stdout=out, stderr=err,
    )
    url = None
    for _ in range(200):
        out.seek(0)
        for line in out:
            if line.startswith("listening on "):
                url = line.split()[-1]
        if url or proc.poll() is not None:
            break
        time.sleep(0.05)
    if url is None:
        proc.kill()
        pytest.exit("the server did not start", 2)
    yield Server(url, token)
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture
def bot(server):
    """A label-bot (oracle teacher) answering while the test runs."""
    with server.admin() as admin:
        labeller = admin.create_labeller(f"bot-{secrets.token_hex(3)}")
    err = None if os.environ.get("TEST_LOG") else subprocess.DEVNULL
    proc = subprocess.Popen(
        [_binary("RLHF_LABEL_BOT_BIN", "label-bot"), "--server", server.url,
         "--token", labeller.token, "--poll-seconds", "0.1"],
        stdout=subprocess.DEVNULL, stderr=err,
    )
    yield labeller
    proc.terminate()
    proc.wait(timeout=10)
