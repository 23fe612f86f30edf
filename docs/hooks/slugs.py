"""MkDocs hook: heading anchors as GitHub makes them, so that one link works in both places.

The validation report (docs/validation/report.md, written by `sphcli validate`) links to its
own sections with GitHub's anchors (`martin--moyce`: every space becomes a hyphen, punctuation
is dropped); Python-Markdown's default slugify collapses the hyphens, which would break those
links and fail `mkdocs build --strict`.
"""
import re


def github_slug(value: str, separator: str) -> str:
    value = re.sub(r"[^\w\- ]", "", value.strip().lower())
    return value.replace(" ", separator)


def on_config(config):
    config.mdx_configs.setdefault("toc", {})["slugify"] = github_slug
    return config
