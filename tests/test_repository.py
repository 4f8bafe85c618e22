"""The repository speaks of the package and its physics only, and stays light to clone.

- No tracked text file (code, comments, docs, tables, records) speaks of the work's history
  instead of the package: sessions, stops, helpers, issue numbers, "this machine". A machine is
  described by its hardware (cores, CPU) where a figure needs it, never by when it ran.
- No tracked file is larger than 1 MB: filled states, checkpoints and sample files are carried
  outside git (``runs/`` is ignored)."""
import os
import re
import subprocess

from conftest import ROOT

#: what the history of the work looks like in text, and what each pattern catches
FORBIDDEN = {
    r"\bsessions?\b": "a session",
    r"\bstops? \d+\b(?!\.\d| s\b| ms\b)": "a numbered stop",
    r"\bhelpers?\b": "a helper",
    r"\bissues? ?#?\d+": "an issue number",
    r"\bthis machine\b": "'this machine' (describe the hardware instead)",
    r"\b(?:the|that|one) (?:\d{4}-\d\d-\d\d|[a-z]+teenth|[a-z]+th) (?:session's |day's )?machine\b": "a machine named by when it ran",
}
#: programming interfaces whose names contain a forbidden word
ALLOWED = (r'scope="session"', r"scope='session'", r"start_new_session", r"session-scoped")
BINARY = (".png", ".jpg", ".h5", ".gz", ".pdf", ".vtu")
MAX_BYTES = 1_000_000


def tracked_files():
    """Tracked files (git), or every file outside runs/ and .git when there is no git."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        return [f for f in out.splitlines() if os.path.exists(os.path.join(ROOT, f))]
    except (OSError, subprocess.CalledProcessError):
        found = []
        for base, dirs, files in os.walk(ROOT):
            dirs[:] = [d for d in dirs if d not in (".git", "runs", "__pycache__", ".pytest_cache")]
            found += [os.path.relpath(os.path.join(base, f), ROOT) for f in files]
        return found


def hits(text):
    """(line number, what, line) for every forbidden word in ``text``."""
    out = []
    for no, line in enumerate(text.splitlines(), start=1):
        clean = line
        for ok in ALLOWED:
            clean = clean.replace(ok, "")
        for pat, what in FORBIDDEN.items():
            if re.search(pat, clean, re.IGNORECASE):
                out.append((no, what, line.strip()[:160]))
    return out


def test_the_word_check_finds_what_it_is_for():
    planted = ("measured in the fifteenth session\nas stop 33 said\na helper ran it\n(issue 11)\n"
               "on this machine\nthe 2026-12-15 machine\n")
    assert [w for _n, w, _l in hits(planted)] == list(FORBIDDEN.values())
    clean = ('@pytest.fixture(scope="session")\nPopen(start_new_session=True)\nstop 0.01 s after it\n'
             "an idle 2-core AMD EPYC machine\nthe issue of a fill\n")
    assert hits(clean) == []


def test_tracked_text_speaks_of_the_package_only():
    me = os.path.relpath(os.path.abspath(__file__), ROOT)
    found = []
    for rel in tracked_files():
        if rel == me or rel.endswith(BINARY):
            continue
        try:
            with open(os.path.join(ROOT, rel), encoding="utf-8") as fh:
                text = fh.read()
        except UnicodeDecodeError:
            continue
        found += [f"{rel}:{no}: {what}: {line}" for no, what, line in hits(text)]
    assert not found, f"{len(found)} place(s):\n" + "\n".join(found[:80])


def test_no_tracked_file_is_larger_than_1_MB():
    big = [(rel, os.path.getsize(os.path.join(ROOT, rel))) for rel in tracked_files()
           if os.path.getsize(os.path.join(ROOT, rel)) > MAX_BYTES]
    assert not big, f"tracked files above {MAX_BYTES} bytes: {big}"
