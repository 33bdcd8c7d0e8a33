"""A wearer is one wearer whatever the Unicode form or the case their name is typed in: the
laptop's registry (``exo wearer``) refuses a second record for them, naming the first."""

from __future__ import annotations

import subprocess
import unicodedata

import pytest

from exo_pbbo.session.store import SessionStore
from tests.helpers import EXO


def _wearer(store, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXO, "wearer", "--store", str(store), *args], capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_exo_wearer_add_refuses_a_name_that_differs_only_in_case_or_unicode_form(tmp_path):
    store = tmp_path / "sessions.db"
    composed = "Zo\u00e9"
    with SessionStore(store) as s:
        s.add_wearer("kim")
        s.add_wearer(composed)
    for again, first in (("Kim", "kim"), (unicodedata.normalize("NFD", composed), composed)):
        res = _wearer(store, "add", again, "--mass", "70")
        assert res.returncode == 2 and f"a wearer named {first!r} exists already" in res.stderr, (again, res.stderr)
        assert "Traceback" not in res.stderr
    shown = _wearer(store, "show", "KIM", "--offline")
    assert shown.returncode == 0 and shown.stdout.startswith("wearer kim:"), shown
    with SessionStore(store) as s:
        for again in ("KIM", "ZOÉ", "zoe\u0301"):
            with pytest.raises(ValueError, match="exists already"):
                s.add_wearer(again)
        assert [w.name for w in s.wearers()] == ["Zoé", "kim"]
        assert s.wearer_id("Kim") == s.wearer_id("kim")  # a session for "Kim" is kim's
        assert s.add_wearer("zoe").name == "zoe"  # without the accent: another name
