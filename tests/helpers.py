"""Helpers shared by the test modules (pytest puts tests/ on sys.path)."""

import re


def set_toml(text: str, section: str, key: str, value: str | None) -> str:
    """Set ``key = value`` (a TOML literal) in ``[section]`` ("" = top level) of a TOML
    text, replacing the existing line or inserting it after the header; None deletes."""
    lines = text.splitlines()
    header = re.compile(r"^\s*\[")
    if section:
        starts = [i for i, ln in enumerate(lines) if re.match(rf"^\s*\[{re.escape(section)}\]", ln)]
        if not starts:
            return text + f"\n[{section}]\n{key} = {value}\n"
        start = starts[0] + 1
    else:
        start = 0
    stop = next((i for i in range(start, len(lines)) if header.match(lines[i])), len(lines))
    for i in range(start, stop):
        if re.match(rf"^\s*{re.escape(key)}\s*=", lines[i]):
            if value is None:
                del lines[i]
            else:
                lines[i] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    assert value is not None, f"{section}.{key} not found to delete"
    lines.insert(start, f"{key} = {value}")
    return "\n".join(lines) + "\n"
