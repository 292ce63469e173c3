"""MkDocs hook: the parameter tables of docs/guide/parameters.md are generated from the
registry at build time, so they cannot go stale."""

from __future__ import annotations

MARKER = "<!-- parameter-table -->"


def _uses(p) -> str:
    uses = [] if p.key is None and p.stage != 1 else ["file"]
    if p.traced:
        uses.append("sweep")
    if p.fittable:
        uses.append(f"fit ({p.fit})")
    return ", ".join(uses)


def _tables() -> str:
    from gearjax import parameters as P

    def bounds(p):
        if p.lo is None:
            return ""
        return p.bounds_text() + ("" if p.plausible is None else f"; plausible {p.plausible[0]:g} to {p.plausible[1]:g}")

    def default(p):
        if isinstance(p.default, bool):  # as TOML writes it
            return f"`{str(p.default).lower()}`"
        return "" if p.default is None else f"`{p.default!r}`"

    out = ["## Per stage", "",
           "In a `[[stage]]` table of the gearbox file as `NAME`; elsewhere `NAME_1`, `NAME_2`, or `NAME` for "
           "both stages at once.", "",
           "| NAME | unit | bounds | default | used by | description |", "|---|---|---|---|---|---|"]
    for n, p in P.REGISTRY.items():
        if p.stage == 1:
            desc = p.description.removesuffix(", stage 1").replace("|", "/")
            out.append(f"| `{p.key}` | {p.unit} | {bounds(p)} | {default(p)} | {_uses(p)} | {desc} |")
    out += ["", "## Gearbox-wide", "",
            "| name | file key | unit | bounds | default | used by | description |", "|---|---|---|---|---|---|---|"]
    for n, p in P.REGISTRY.items():
        if p.stage is None:
            key = "" if p.key is None else (f"`{p.key}`" if p.section == "" else f"`[{p.section}] {p.key}`")
            out.append(f"| `{n}` | {key} | {p.unit} | {bounds(p)} | {default(p)} | {_uses(p)} | "
                       f"{p.description.replace('|', '/')} |")
    return "\n".join(out)


def on_page_markdown(markdown, page, config, files):
    if MARKER in markdown:
        return markdown.replace(MARKER, _tables())
    return markdown
