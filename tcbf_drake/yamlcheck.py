"""One safe path for every YAML file the program reads (scenarios, vehicle files): checks that
run on the raw text, in time linear in its length, before any parser builds anything.

:func:`check_yaml_file` refuses, in this order:

1. a file larger than the caller's cap (from ``stat``, before reading a byte);
2. nesting deeper than :data:`MAX_DEPTH` levels (flow brackets ``[ {`` plus block indentation
   levels plus the ``- `` / ``? `` indicators that open a node on the same line), measured by
   one pass over the characters that follows quotes and comments. (PyYAML's tokenizer is
   quadratic in the flow depth: a 160 KB file of ``[[[…`` took 268 s, measured; a recursive
   composer would overflow the stack. The count errs toward refusing: a bracket inside a plain
   scalar is counted as nesting.)
3. YAML aliases ``*name`` (an alias "bomb" of 1 KB expands to gigabytes): PyYAML's tokenizer,
   which expands nothing, run only after 2. has bounded its cost.

Every refusal is a :class:`UnsafeYamlError` (a ``ValueError``) whose message names the file,
says what was expected and what was found, and is at most about 300 characters.
"""

from __future__ import annotations

from pathlib import Path

from tcbf_drake.messages import cut

#: The deepest nesting accepted (a scenario needs about 5).
MAX_DEPTH = 64


class UnsafeYamlError(ValueError):
    """A YAML file refused before parsing (too large, too deep, aliases, malformed)."""


def nesting_depth(text: str, limit: int = MAX_DEPTH) -> tuple[int, int]:
    """``(depth, line)``: the deepest nesting of ``text`` (module docstring) and the 1-based line
    where it is first reached, stopping early once ``depth > limit``. Linear in ``len(text)``."""
    flow = 0
    indents: list[int] = []
    quote = ""  # "'" or '"' inside a quoted scalar (which may span lines)
    deepest, where = 0, 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        i, n = 0, len(line)
        block = 0
        if not quote and flow == 0:
            stripped = line.lstrip(" ")
            if stripped and not stripped.startswith("#"):
                indent = n - len(stripped)
                while indents and indent < indents[-1]:
                    indents.pop()
                if not indents or indent > indents[-1]:
                    indents.append(indent)
                # "- - - x": each indicator opens one more node on this line
                j = indent
                while j + 1 < n and line[j] in "-?" and line[j + 1] == " ":
                    block += 1
                    j += 2
                    while j < n and line[j] == " ":
                        j += 1
        prev = " "
        while i < n:
            ch = line[i]
            if quote == "'":
                if ch == "'":
                    if i + 1 < n and line[i + 1] == "'":
                        i += 1  # '' is an escaped quote
                    else:
                        quote = ""
            elif quote == '"':
                if ch == "\\":
                    i += 1  # skip the escaped character
                elif ch == '"':
                    quote = ""
            elif ch == "#" and prev in " \t":
                break  # a comment: the rest of the line
            elif ch in "'\"" and prev in " \t[{,:-?":
                quote = ch
            elif ch in "[{":
                flow += 1
            elif ch in "]}":
                flow = max(0, flow - 1)
            depth = len(indents) + block + flow
            if depth > deepest:
                deepest, where = depth, lineno
                if deepest > limit:
                    return deepest, where
            prev = ch
            i += 1
        depth = len(indents) + block + flow
        if depth > deepest:
            deepest, where = depth, lineno
            if deepest > limit:
                return deepest, where
    return deepest, where


def check_yaml_file(path, *, max_bytes: int, what: str = "YAML file") -> str:
    """The text of ``path`` once it passed the checks of the module docstring; raises
    :class:`UnsafeYamlError` otherwise (``what`` names the kind of file in the message)."""
    import yaml

    p = Path(path)
    size = p.stat().st_size
    if size > max_bytes:
        raise UnsafeYamlError(f"{p}: a {what} is at most {max_bytes} bytes, got {size}")
    text = p.read_text(encoding="utf-8", errors="replace")
    depth, line = nesting_depth(text)
    if depth > MAX_DEPTH:
        raise UnsafeYamlError(
            f"{cut(p, 120)}: a {what} nests at most {MAX_DEPTH} levels deep, got more than "
            f"{MAX_DEPTH} at line {line}"
        )
    try:
        for token in yaml.scan(text):
            if isinstance(token, yaml.AliasToken):
                raise UnsafeYamlError(
                    f"{cut(p, 120)}: YAML aliases are not accepted in a {what} (alias "
                    f"{cut('*' + str(token.value), 60)} at line {token.start_mark.line + 1})"
                )
    except yaml.YAMLError as e:
        raise UnsafeYamlError(f"{cut(p, 120)}: malformed YAML: {cut(e)}") from None
    return text
