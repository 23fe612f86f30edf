"""Generate the Markdown case-file reference from the schema's field metadata."""
from __future__ import annotations

import dataclasses
import typing

from sphcli.case.load import range_text
from sphcli.case.schema import Case, is_table_array, unwrap_optional
from sphcli.case.tomltext import toml_repr


def reference_markdown() -> str:
    """One section per TOML table: key | type | default | unit | allowed | meaning."""
    out = [
        "# Case-file reference",
        "",
        "A case is a TOML file. Keys not listed here are rejected. Any key can be overridden "
        "on the command line with `--set KEY=VALUE` (VALUE is TOML, or a bare string), e.g. "
        "`--set time.end=0.5`, `--set particles.kernel=cubic_spline`, "
        "`--set blocks.0.lower=[0,0]` (arrays of tables are indexed from 0).",
        "",
    ]
    for f in dataclasses.fields(Case):
        tp = unwrap_optional(typing.get_type_hints(Case)[f.name])
        if is_table_array(tp):
            _section(typing.get_args(tp)[0], f"[[{f.name}]]", f, out)
        else:
            _section(tp, f"[{f.name}]", f, out)
    return "\n".join(out).rstrip() + "\n"


def _section(cls, header: str, owner: dataclasses.Field, out: list[str]) -> None:
    name = header.strip("[]")
    out += [f"## `{header}`", "", _cell(owner.metadata["doc"])
            + (" Required." if owner.metadata.get("required") else ""), ""]
    hints = typing.get_type_hints(cls)
    rows, subtables = [], []
    for f in dataclasses.fields(cls):
        tp = unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            subtables.append((tp, f"[{name}.{f.name}]", f))
            continue
        if is_table_array(tp):  # e.g. [[blocks.subtract]]
            subtables.append((typing.get_args(tp)[0], f"[[{name}.{f.name}]]", f))
            continue
        rows.append(f"| `{f.name}` | {_type_name(tp, f)} | {_default(f)} | {f.metadata['unit']} "
                    f"| {_allowed(f)} | {_cell(f.metadata['doc'])} |")
    if rows:
        out += ["| key | type | default | unit | allowed | meaning |",
                "|---|---|---|---|---|---|", *rows, ""]
    for tp, head, f in subtables:
        _section(tp, head, f, out)


def _type_name(tp, f) -> str:
    names = {float: "float", int: "integer", bool: "boolean", str: "string"}
    expr = f.metadata.get("expression")
    if expr is not None:  # numbers or expressions (sphcli.expressions) in strings
        names[str] = f"expression in {'x, y(, z)' if expr == 'xyz' else expr}"
        names[float | str] = f"float or {names[str]}"
        names[float | str | None] = names[float | str]
    if typing.get_origin(tp) is tuple:
        inner = typing.get_args(tp)[0]
        if typing.get_origin(inner) is tuple:  # array of vectors
            each = " (`dimension` items each)" if f.metadata.get("length") == "dim" else ""
            return f"array of arrays of {names[typing.get_args(inner)[0]]}{each}"
        item = names[inner]
        size = " (`dimension` items)" if f.metadata.get("length") == "dim" else ""
        return f"array of {item}{size}"
    if expr is not None and tp is str:  # a named value, or an expression
        return f"string or {names[str]}"
    return names[tp]


def _default(f) -> str:
    if f.metadata.get("required"):
        return "**required**"
    if f.default is None:
        return "*unset*"
    return f"`{toml_repr(f.default)}`"


def _allowed(f) -> str:
    parts = []
    if (rng := range_text(f.metadata)) is not None:
        parts.append(rng)
    if (choices := f.metadata.get("choices")) is not None:
        try:
            parts.append(", ".join(f"`{c}`" for c in choices()))
        except ImportError:
            parts.append("see registry")
        if f.metadata.get("expression"):
            parts[-1] += ", or an expression"
    return _cell("; ".join(parts))


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


BEGIN = "<!-- case-reference:begin"
END = "<!-- case-reference:end -->"


def embedded_block() -> str:
    """The reference as embedded in docs/case-files.md: headings one level down."""
    body = reference_markdown().split("\n", 2)[2]  # drop the document title
    return body.replace("\n## ", "\n### ").replace("\n# ", "\n## ").strip() + "\n"


def update_embedded(path) -> bool:
    """Rewrite the generated block of a Markdown file (docs/case-files.md); True if it changed."""
    from pathlib import Path

    p = Path(path)
    text = p.read_text()
    a = text.index(BEGIN)
    a = text.index("\n", a) + 1
    b = text.index(END)
    new = text[:a] + embedded_block() + text[b:]
    if new != text:
        p.write_text(new)
    return new != text


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 1:
        print("updated" if update_embedded(sys.argv[1]) else "up to date", sys.argv[1])
    else:
        print(reference_markdown(), end="")
