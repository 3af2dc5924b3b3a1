"""A Sphinx extension of afismc's docs: the experiment-file reference, generated from the config
dataclasses' own fields (their types, defaults, ranges and docs: the ones ``afismc list --params``
prints), so the page cannot drift from the code.  Written by hand because the page is a table
per config table, which autodoc's per-class pages do not give."""

from __future__ import annotations

from pathlib import Path


def _cell(x) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def write_reference(app) -> None:
    from afismc.apps.cli import _config_classes
    from afismc.config import describe

    lines = ["# Every key of an experiment file", "",
             "Generated from the config dataclasses when the docs are built (`afismc list --params NAME` prints "
             "the same tables). A key not listed is refused, naming the file, the key and the allowed keys.", ""]
    for name, cls in _config_classes().items():
        doc = " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())
        lines += [f"## `{name}`", "", _cell(doc), "", "| key | type | default | range | doc |", "|---|---|---|---|---|"]
        for row in describe(cls):
            lines.append("| " + " | ".join(_cell(f"`{row[k]}`" if k in ("key", "default") else row[k])
                                           for k in ("key", "type", "default", "range", "doc")) + " |")
        lines.append("")
    out = Path(app.srcdir) / "generated" / "experiment_keys.md"
    out.parent.mkdir(exist_ok=True)
    text = "\n".join(lines) + "\n"
    if not out.exists() or out.read_text() != text:
        out.write_text(text)


def setup(app):
    app.connect("builder-inited", write_reference)
    return {"parallel_read_safe": True}
