"""The documentation in docs/ is complete, self-contained and points only at things that exist."""

import dataclasses
import re
from pathlib import Path

from mpcbook.cli import build_parser
from mpcbook.params import MPCParams

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: The agreed labels of docs/paper-notes.md, in order (code, chapters and messages cite them).
PAPER_NOTE_LABELS = ["exact-embedding", "bc-shape", "schedule-contains-input", "yaw-equation", "road-constraints",
                     "point-vehicle", "road-reconstruction", "tangent-construction", "atan2", "rate-limits",
                     "euler-low-speed", "one-over-vx", "tyre-limits", "standstill", "sparse-condensed"]
#: Files whose references to documents outside the repository are being rewritten elsewhere (the LPVMPC
#: restructuring); each leaves this set when its rewrite lands.
PENDING_ELSEWHERE: set[str] = set()


def _texts():
    files = [ROOT / "README.md", *DOCS.rglob("*.md"), *DOCS.rglob("*.yml"), *(ROOT / "chapters").glob("*.md"),
             *(ROOT / "mpcbook").rglob("*.py"), *(ROOT / "mpcbook").rglob("*.toml")]
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        if not any(rel == p or rel.startswith(p + "/") for p in PENDING_ELSEWHERE):
            yield rel, path.read_text(encoding="utf-8")


def test_paper_notes_have_exactly_the_agreed_labels():
    text = (DOCS / "paper-notes.md").read_text(encoding="utf-8")
    labels = re.findall(r"^\(([a-z0-9-]+)\)=\n#", text, flags=re.MULTILINE)
    assert labels == ["paper-notes", *PAPER_NOTE_LABELS]
    for label in PAPER_NOTE_LABELS:  # each section says where the code and a chapter or test show it
        section = re.split(r"\n\([a-z0-9-]+\)=\n", text.split(f"({label})=")[1])[0]
        assert "- Code:" in section and "- Shown:" in section, label


def test_nothing_points_outside_the_repository():
    pattern = re.compile(r"\.\./shared|[Ii]ssue [0-9]+|NOTES\.md|CONTRACT\.md|STYLE\.md")
    found = [f"{rel}: {m.group(0)}" for rel, text in _texts() for m in pattern.finditer(text)]
    assert not found


def test_every_cited_file_and_label_exists():
    labels = set(re.findall(r"^\(([a-z0-9-]+)\)=", "\n".join(p.read_text(encoding="utf-8") for p in [
        *DOCS.glob("*.md"), *(ROOT / "chapters").glob("*.md")]), flags=re.MULTILINE))
    missing = []
    for rel, text in _texts():
        for path in re.findall(r"(?<![\w/.])((?:docs|tests|mpcbook|chapters)/[\w./-]+\.(?:md|py|toml|csv|yml|png))",
                               text):
            if not (ROOT / path).exists():
                missing.append(f"{rel} cites {path}")
        for label in re.findall(r"docs/paper-notes\.md, ([a-z0-9-]+)", text):
            if label not in PAPER_NOTE_LABELS:
                missing.append(f"{rel} cites the paper note {label!r}")
        for label in re.findall(r"\{ref\}`(?:[^`<]*<)?([a-z0-9-]+)>?`", text):
            if label not in labels:
                missing.append(f"{rel} refers to the label {label!r}")
        for doc in re.findall(r"\{doc\}`(?:[^`<]*<)?([\w/]+)>?`", text):
            base = ROOT / "chapters" if rel.startswith("chapters/") else DOCS
            if not ((base / f"{doc}.md").exists() or (ROOT / f"{doc}.md").exists()):  # the book stages chapters/
                missing.append(f"{rel} refers to the document {doc!r}")
    assert not missing


def test_the_command_line_reference_covers_every_subcommand():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    for name, sub in commands.items():
        assert f"## `mpcbook {name}`" in text, name
        for action in sub._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert option in text, f"mpcbook {name} {option}"
    for future in ("assign", "grade", "campaign"):  # being added elsewhere: their sections are waiting
        assert f"## `mpcbook {future}`" in text


def test_the_file_format_reference_covers_every_key(tmp_path):
    from mpcbook import simulate

    text = (DOCS / "file-formats.md").read_text(encoding="utf-8")
    keys = [f.name for f in dataclasses.fields(MPCParams)]
    assert [k for k in keys if f"`{k}`" not in text] == []
    result = simulate("paper-obstacle", "lpvmpc", steps=2)
    data = result.to_dict()
    assert [k for k in data if f"`{k}`" not in text] == []
    assert [k for k in data["summary"] if f"`{k}`" not in text] == []
    assert [k for k in data["summary"]["steering"] if f"`{k}`" not in text] == []


def test_the_readme_is_a_guide_and_the_measurements_live_in_the_docs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme) < 9000 and re.search(r"\d ms\b", readme) is None  # no timing tables in the guide
    assert "docs/design.md" in readme and "(design-measurements)=" in (DOCS / "design.md").read_text(encoding="utf-8")
    assert re.findall(r"^```\n(make \w+) .*\n(make \w+) ", readme, flags=re.MULTILINE) == [("make reproduce",
                                                                                            "make test")]
