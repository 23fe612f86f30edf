"""TOML text as case and study files use it: the line of each key (tomllib reports none),
the position of a syntax error, a value written back as TOML, and a --set value parsed.

Keys are dotted paths in the --set syntax, an array's entries indexed by number:
``blocks.0.upper``."""
from __future__ import annotations

import re
import tomllib


def syntax_error_at(exc: tomllib.TOMLDecodeError, text: str) -> tuple[int, str]:
    """(line, message) of a tomllib syntax error in ``text``, the message without the
    position tomllib appends to it."""
    # Python 3.11's TOMLDecodeError carries the position only in its message.
    message = str(exc)
    m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    if m:
        line = int(m.group(1))
        message = f"{message[:m.start()]} (column {m.group(2)})"
    else:
        m = re.search(r"\s*\(at end of document\)$", message)
        line = max(1, len(text.splitlines()))
        if m:
            message = f"{message[:m.start()]} (at end of document)"
    return line, f"TOML syntax error: {message}"


def parse_value(raw: str):
    """A --set VALUE: TOML when it parses as one value, else the bare string."""
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return raw
    return parsed["v"] if list(parsed) == ["v"] else raw


def toml_repr(value) -> str:
    """A value as it would be written in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_repr(v) for v in value) + "]"
    return str(value)


def _join(path: str, name) -> str:
    return f"{path}.{name}" if path else str(name)


# --- line locator -----------------------------------------------------------------------
# tomllib reports no positions for keys, so scan the text: table headers (with the index of
# repeated [[array]] headers), key = value lines (dotted keys too), and keys inside inline
# tables and arrays (which may span lines), mapping each dotted path to its line.

_PART = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_DOTTED = rf"{_PART}(?:\s*\.\s*{_PART})*"
_ARRAY_HEADER = re.compile(rf"\s*\[\[\s*({_DOTTED})\s*\]\]")
_HEADER = re.compile(rf"\s*\[\s*({_DOTTED})\s*\]")
_KEYVAL = re.compile(rf"\s*({_DOTTED})\s*=")


def _split_dotted(text: str) -> list[str]:
    parts = re.findall(_PART, text)
    return [p[1:-1] if p[0] in "\"'" else p for p in parts]


class _Locator:
    def __init__(self):
        self.lines: dict[str, int] = {}
        self.arrays: dict[str, int] = {}  # [[array]] path -> number of tables so far
        self.table = ""
        self.stack: list[list] = []  # open inline containers: [kind, path, index]
        self.value_path = ""  # path of the value being scanned
        self.expect_key = False
        self.in_string: str | None = None  # open multi-line string delimiter

    def record(self, path: str, lineno: int, exact: bool = True) -> None:
        if exact:
            self.lines[path] = lineno
        else:
            self.lines.setdefault(path, lineno)

    def record_dotted(self, base: str, parts: list[str], lineno: int) -> str:
        path = base
        for i, part in enumerate(parts):
            path = _join(path, part)
            self.record(path, lineno, exact=i == len(parts) - 1)
        return path

    def resolve(self, parts: list[str], lineno: int) -> str:
        """Header path, each [[array]] along it resolved to its latest table."""
        path = ""
        for part in parts:
            path = _join(path, part)
            if path in self.arrays:
                path = _join(path, self.arrays[path] - 1)
            self.record(path, lineno, exact=False)
        return path

    def feed(self, line: str, lineno: int) -> None:
        if self.in_string is None and not self.stack:
            if m := _ARRAY_HEADER.match(line):
                parts = _split_dotted(m.group(1))
                name = _join(self.resolve(parts[:-1], lineno), parts[-1])
                self.arrays[name] = self.arrays.get(name, 0) + 1
                self.record(name, lineno, exact=False)
                self.table = _join(name, self.arrays[name] - 1)
                self.record(self.table, lineno)
                return
            if m := _HEADER.match(line):
                self.table = self.resolve(_split_dotted(m.group(1)), lineno)
                self.record(self.table, lineno)
                return
            if m := _KEYVAL.match(line):
                self.value_path = self.record_dotted(self.table, _split_dotted(m.group(1)), lineno)
                self.scan(line, m.end(), lineno)
            return
        self.scan(line, 0, lineno)

    def scan(self, line: str, i: int, lineno: int) -> None:
        """Walk a value, tracking inline tables/arrays and skipping strings and comments."""
        while i < len(line):
            if self.in_string is not None:
                end = line.find(self.in_string, i)
                if end < 0:
                    return
                i, self.in_string = end + 3, None
                continue
            c = line[i]
            if self.expect_key and (m := _KEYVAL.match(line, i)):
                self.expect_key = False
                self.value_path = self.record_dotted(self.stack[-1][1], _split_dotted(m.group(1)),
                                                     lineno)
                i = m.end()
                continue
            if line.startswith(('"""', "'''"), i):
                self.in_string = line[i:i + 3]
                i += 3
                continue
            if c in "\"'":
                i = self._skip_string(line, i)
                continue
            if c == "#":
                return
            if c in "{[":
                path = self.value_path
                if self.stack and self.stack[-1][0] == "[":
                    top = self.stack[-1]
                    path = _join(top[1], top[2])
                    self.record(path, lineno, exact=False)
                self.stack.append([c, path, 0])
                self.expect_key = c == "{"
            elif c == ",":
                if self.stack and self.stack[-1][0] == "[":
                    self.stack[-1][2] += 1
                elif self.stack:
                    self.expect_key = True
            elif c in "}]" and self.stack:
                self.stack.pop()
                self.expect_key = False
                if not self.stack:
                    return
            i += 1

    @staticmethod
    def _skip_string(line: str, i: int) -> int:
        quote, j = line[i], i + 1
        while j < len(line):
            if quote == '"' and line[j] == "\\":
                j += 2
                continue
            if line[j] == quote:
                return j + 1
            j += 1
        return j


def locate_keys(text: str) -> dict[str, int]:
    """Dotted key path (``blocks.0.upper``) -> line number, for every key, table and array
    entry in the text."""
    locator = _Locator()
    for lineno, line in enumerate(text.splitlines(), start=1):
        locator.feed(line, lineno)
    return locator.lines
