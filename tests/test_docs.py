"""The project's documentation (``docs/``) against the tree and the code it describes.

- Every reference to a documentation page in the tree (``docs/method.md``, optionally
  with a section: ``docs/method.md, 'Conventions'``), in code, tests, scripts, the README
  and the pages themselves, names a page that exists and a section title it has; the old
  references to a design document outside the repository are gone; relative links
  between the pages resolve.
- Every ``curl`` example of ``docs/http.md`` calls a path and method that the committed
  ``openapi/openapi.json`` declares, and shows the output it printed.
- Every dotted name of the code the pages cite (``models.estimators.train``) exists.
- The settings table of ``docs/operating.md`` lists every ``BRDF_*`` setting with the
  default of `service.settings.Settings`, and nothing else.
"""

from __future__ import annotations

import importlib
import json
import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.settings import Settings

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SPEC = ROOT / "openapi" / "openapi.json"

#: Where references may live: the packages, tests, scripts and the top-level files.
_SCANNED = ("models", "service", "client", "tests", "benchmarks", "scripts", "docs", "deploy")
_TOP_FILES = ("README.md", "Dockerfile", "compose.yaml", "pyproject.toml")
_SUFFIXES = {".py", ".js", ".html", ".css", ".md", ".yaml", ".yml", ".toml", ".conf", ""}
_SKIPPED_DIRS = {"node_modules", "__pycache__", ".venv", "vendor"}

#: ``docs/NAME.md`` and, optionally, ``, 'Section title'`` (the title may wrap onto the next
#: line, after a comment marker).
_REFERENCE = re.compile(
    r"docs/(?P<page>[A-Za-z0-9_-]+\.md)(?:,\s*(?:(?://|#)\s*)?'(?P<section>[^'\n]+(?:\n[^'\n]*)?)')?"
)
#: What the code cited before docs/ existed: a document that is not in the repository.
_STALE = re.compile(r"\bDESIGN(?:\.md| section| §|'s)|\bshared/reference\b")


def _scanned_files() -> Iterator[Path]:
    for name in _TOP_FILES:
        if (ROOT / name).is_file():
            yield ROOT / name
    for top in _SCANNED:
        for path in sorted((ROOT / top).rglob("*")):
            if not path.is_file() or _SKIPPED_DIRS & set(path.relative_to(ROOT).parts):
                continue
            if path.suffix in _SUFFIXES:
                yield path


def _text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return ""


def _without_code(markdown: str) -> str:
    """The Markdown outside fenced code blocks."""
    return re.sub(r"^```.*?^```", "", markdown, flags=re.S | re.M)


def headings(markdown: str) -> set[str]:
    """The section titles of a Markdown page (outside code blocks)."""
    return {
        match.group(1).strip()
        for match in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", _without_code(markdown), re.M)
    }


def _normalise(section: str) -> str:
    return " ".join(re.sub(r"\s*(?://|#)\s*", " ", section).split())


def broken_references(text: str, pages: dict[str, set[str]]) -> list[str]:
    """The references of a text to pages or sections that do not exist."""
    broken = []
    for match in _REFERENCE.finditer(text):
        page, section = match.group("page"), match.group("section")
        if page not in pages:
            broken.append(f"docs/{page} (no such page)")
        elif section is not None and _normalise(section) not in pages[page]:
            broken.append(f"docs/{page}, '{_normalise(section)}' (no such section)")
    return broken


def _pages() -> dict[str, set[str]]:
    return {path.name: headings(_text(path)) for path in DOCS.glob("*.md")}


class TestReferences:
    def test_the_pages_exist(self) -> None:
        assert {"README.md", "method.md", "architecture.md", "http.md", "operating.md"} <= set(
            _pages()
        )

    def test_every_reference_names_an_existing_page_and_section(self) -> None:
        pages = _pages()
        broken = {}
        count = 0
        for path in _scanned_files():
            if path == Path(__file__).resolve():  # its own examples are made up
                continue
            text = _text(path)
            count += len(_REFERENCE.findall(text))
            problems = broken_references(text, pages)
            if problems:
                broken[str(path.relative_to(ROOT))] = problems
        assert not broken, f"references to missing docs pages or sections: {broken}"
        assert count >= 30, f"only {count} references to docs/ found; did the scan miss files?"

    def test_no_reference_to_a_document_outside_the_repository(self) -> None:
        stale = [
            f"{path.relative_to(ROOT)}:{number}: {line.strip()}"
            for path in _scanned_files()
            if path != Path(__file__).resolve()
            for number, line in enumerate(_text(path).splitlines(), 1)
            if _STALE.search(line)
        ]
        assert not stale, "cite docs/ instead:\n" + "\n".join(stale)

    def test_the_checker_finds_a_missing_page_or_section(self) -> None:
        pages = {"method.md": {"Conventions", "Units"}}
        assert broken_references("see docs/method.md, 'Conventions'", pages) == []
        assert broken_references("see docs/method.md,\n    // 'Units' here", pages) == []
        assert broken_references("docs/method.md, 'Convention'", pages) == [
            "docs/method.md, 'Convention' (no such section)"
        ]
        assert broken_references("docs/nothing.md", pages) == ["docs/nothing.md (no such page)"]

    def test_headings_ignore_code_blocks(self) -> None:
        page = "# Title\n\n## Real\n\n```sh\n# a shell comment\n```\n### Deeper\n"
        assert headings(page) == {"Title", "Real", "Deeper"}

    def test_relative_links_between_pages_resolve(self) -> None:
        missing = [
            f"{path.name}: {target}"
            for path in DOCS.glob("*.md")
            for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", _without_code(_text(path)))
            if "://" not in target and not (path.parent / target).exists()
        ]
        assert not missing, missing


#: A dotted name of the project's code in backticks, e.g. `models.estimators.train`.
_CODE_NAME = re.compile(
    r"`((?:models|service|brdf_client|benchmarks)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)(?:\(\))?`"
)


def unresolved_names(markdown: str) -> list[str]:
    """The dotted code names of a page that are not a module or an attribute of one."""
    missing = []
    for name in sorted(set(_CODE_NAME.findall(markdown))):
        parts = name.split(".")
        for split in range(len(parts), 0, -1):
            try:
                value: object = importlib.import_module(".".join(parts[:split]))
            except ImportError:
                continue
            try:
                for attribute in parts[split:]:
                    value = getattr(value, attribute)
            except AttributeError:
                missing.append(name)
            break
        else:
            missing.append(name)
    return missing


class TestCodeNames:
    def test_every_code_name_in_the_pages_exists(self) -> None:
        missing = {
            path.name: names
            for path in sorted(DOCS.glob("*.md"))
            if (names := unresolved_names(_text(path)))
        }
        assert not missing, f"the docs name code that does not exist: {missing}"

    def test_every_file_path_in_the_pages_exists(self) -> None:
        pattern = (
            r"`((?:models|service|client|tests|benchmarks|scripts|deploy|openapi|\.ci)/[\w./-]*)`"
        )
        missing = [
            f"{path.name}: {name}"
            for path in sorted(DOCS.glob("*.md"))
            for name in sorted(set(re.findall(pattern, _text(path))))
            if not (ROOT / name).exists()
        ]
        assert not missing, f"the docs name files that do not exist: {missing}"

    def test_a_renamed_function_is_caught(self) -> None:
        page = "`models.estimators.train` and `models.estimators.trian`, `models.nothing.x`"
        assert unresolved_names(page) == ["models.estimators.trian", "models.nothing.x"]


# -- the curl examples of docs/http.md ------------------------------------------------------

_METHOD_FLAGS = {"-d", "--data", "--data-binary", "--data-raw", "-F", "--form"}
_SEPARATORS = {"|", "||", ";", "&&", "(", ")", "$(", "&"}


def _logical_lines(block: str) -> Iterator[str]:
    """Shell lines of a block: continuations joined, quoted newlines kept, heredocs skipped."""
    lines = iter(block.splitlines())
    current = ""
    for line in lines:
        if current == "" and re.search(r"<<\s*'?(\w+)'?", line):
            end = re.search(r"<<\s*'?(\w+)'?", line).group(1)  # type: ignore[union-attr]
            for body in lines:
                if body.strip() == end:
                    break
            continue
        current = f"{current}\n{line}" if current else line
        if current.endswith("\\"):
            current = current[:-1]
            continue
        try:
            shlex.split(current, comments=True)
        except ValueError:  # a quoted string goes on over the next line
            continue
        yield current
        current = ""
    if current:
        yield current


def curl_calls(block: str) -> list[tuple[str, str]]:
    """(method, path) of every ``curl`` of a shell block that calls ``$BRDF``."""
    calls = []
    for line in _logical_lines(block):
        lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        tokens = list(lexer)
        for start, token in enumerate(tokens):
            if token != "curl":
                continue
            args = []
            for arg in tokens[start + 1 :]:
                if arg in _SEPARATORS:
                    break
                args.append(arg)
            urls = [a for a in args if a.startswith("$BRDF")]
            assert len(urls) == 1, f"one $BRDF URL per curl expected: {line}"
            path = urls[0].removeprefix("$BRDF").split("?")[0]
            if "-X" in args:
                method = args[args.index("-X") + 1].upper()
            elif _METHOD_FLAGS & set(args):
                method = "POST"
            else:
                method = "GET"
            calls.append((method, path))
    return calls


def _spec_operations() -> list[tuple[re.Pattern[str], set[str], str]]:
    spec = json.loads(SPEC.read_text(encoding="utf-8"))
    operations = []
    for template, item in spec["paths"].items():
        pattern = "".join(
            "[^/]+" if part.startswith("{") else re.escape(part)
            for part in re.split(r"(\{[^}]+\})", template)
        )
        methods = {m.upper() for m in item if m in {"get", "post", "put", "delete", "patch"}}
        operations.append((re.compile(pattern), methods, template))
    return operations


def _http_blocks() -> list[tuple[str, str | None]]:
    """Each ``sh`` block of docs/http.md and the ``text`` block right after it (or None)."""
    text = (DOCS / "http.md").read_text(encoding="utf-8")
    return [
        (match.group(1), match.group(2))
        for match in re.finditer(r"```sh\n(.*?)```\n(?:\n```text\n(.*?)```)?", text, re.S)
    ]


class TestHttpExamples:
    def test_every_curl_calls_an_operation_of_the_committed_spec(self) -> None:
        operations = _spec_operations()
        calls = [call for block, _ in _http_blocks() for call in curl_calls(block)]
        unknown = []
        for method, path in calls:
            matches = [(ms, t) for pattern, ms, t in operations if pattern.fullmatch(path)]
            if not any(method in methods for methods, _ in matches):
                unknown.append(f"{method} {path} (matches {[t for _, t in matches]})")
        assert not unknown, f"curl examples outside openapi/openapi.json: {unknown}"
        assert len(calls) >= 30, f"only {len(calls)} curl calls found in docs/http.md"
        assert {m for m, _ in calls} >= {"GET", "POST", "DELETE"}

    def test_every_example_shows_its_output(self) -> None:
        missing = [block for block, output in _http_blocks() if not (output or "").strip()]
        assert not missing, f"examples without their output: {missing}"

    def test_the_parser_reads_methods_and_paths(self) -> None:
        block = (
            'X=$(curl -sS "$BRDF/v1/rigs" -d \'{\n  "a": 1}\' | jq -r .id)\n'
            'curl -sS -X DELETE \\\n  "$BRDF/v1/rigs/$X?cascade=true"; curl "$BRDF/v1/health"\n'
            "python - <<'EOF'\ncurl is not called here\nEOF\n"
            "jq . a.json | curl -F images=@a.npy \"$BRDF/v1/objects\" | jq '.a | .b'\n"
        )
        assert curl_calls(block) == [
            ("POST", "/v1/rigs"),
            ("DELETE", "/v1/rigs/$X"),
            ("GET", "/v1/health"),
            ("POST", "/v1/objects"),
        ]

    def test_a_path_outside_the_spec_is_caught(self) -> None:
        operations = _spec_operations()
        assert not any(p.fullmatch("/v1/rigs/$RIG/nothing") for p, _, _ in operations)
        assert any(p.fullmatch("/v1/objects/$O/pixels/9,2") for p, _, _ in operations)


# -- the settings table of docs/operating.md ------------------------------------------------


def settings_table(markdown: str) -> dict[str, str]:
    """``BRDF_NAME`` -> the default cell's first backticked value, from the table rows."""
    rows = {}
    for match in re.finditer(r"^\| `(BRDF_[A-Z0-9_]+)` \| `([^`]*)`", markdown, re.M):
        rows[match.group(1)] = match.group(2)
    return rows


def _documented_default(cell: str, default: object) -> bool:
    if default is None or default == []:
        return cell == "none"
    if isinstance(default, bool):
        return cell == str(default).lower()
    if isinstance(default, Path):
        return Path(cell) == default
    if isinstance(default, int | float):
        return float(cell.replace(",", "").replace("_", "")) == float(default)
    return cell == str(default)


class TestSettingsTable:
    def test_every_setting_is_documented_with_its_default(self) -> None:
        rows = settings_table((DOCS / "operating.md").read_text(encoding="utf-8"))
        fields = {f"BRDF_{name.upper()}": info for name, info in Settings.model_fields.items()}
        assert sorted(set(fields) - set(rows)) == [], (
            "add these settings to docs/operating.md, 'Settings'"
        )
        assert sorted(set(rows) - set(fields)) == [], "these documented settings do not exist"
        wrong = {}
        for variable, info in fields.items():
            default = info.get_default(call_default_factory=True)
            if not _documented_default(rows[variable], default):
                wrong[variable] = (rows[variable], default)
        assert not wrong, f"documented defaults differ from service/settings.py: {wrong}"

    @pytest.mark.parametrize(
        ("cell", "default", "expected"),
        [
            ("67108864", 64 * 1024 * 1024, True),
            ("15.0", 15.0, True),
            ("16", 15.0, False),
            ("none", None, True),
            ("false", False, True),
            ("./data", Path("data"), True),
            ("float32", "float32", True),
            ("float16", "float32", False),
        ],
    )
    def test_defaults_compare_by_value(self, cell: str, default: object, expected: bool) -> None:
        assert _documented_default(cell, default) is expected
