"""Reading a scenario file, safely: a small regular file of UTF-8 text, parsed as YAML with
no duplicate key, YAML 1.2 floats and a bound on what aliases expand to. Every problem is
a one-line :class:`~prpr_nlp.exceptions.ScenarioError`, with no line of the file quoted."""

from __future__ import annotations

from pathlib import Path
import re
import stat

import yaml

from ..exceptions import ScenarioError

#: Largest scenario file read (bytes): the bundled scenarios are about 4 KB.
MAX_SCENARIO_BYTES = 1024 * 1024
#: Most nodes a scenario may expand to, aliases included (the bundled ones: about 300).
MAX_YAML_NODES = 100_000

# YAML 1.2 floats: 5e-3 and 1E6 are numbers (YAML 1.1, PyYAML's default, needs a dot).
# A digit is needed on one side of the dot: a bare ``.`` (or ``-.``) is a string, as in YAML 1.2 (it was
# resolved as a float and failed: ``name: .`` gave "could not convert string to float").
_FLOAT_12 = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, with YAML 1.2 floats, duplicate keys refused (naming the key and
    its line) and a bound on the size a document expands to through aliases."""

    yaml_implicit_resolvers = {k: [r for r in v if r[0] != "tag:yaml.org,2002:float"]
                               for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    key = key_node.value
                    if key in seen:
                        raise ScenarioError("scenario", f"duplicate key {_short(key)!r} at line "
                                                        f"{key_node.start_mark.line + 1} (first at line {seen[key]})",
                                            None, show_value=False)
                    seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _short(text: str, n: int = 40) -> str:
    return text if len(text) <= n else text[: n - 4] + " ..."


def _expanded_nodes(node, limit: int) -> int:
    """Nodes of the composed document counted with every alias expanded, stopping past
    ``limit``; a node that contains itself (a recursive alias) counts as past the limit."""
    count, stack, path = 0, [(node, False)], set()
    while stack:
        n, leaving = stack.pop()
        if leaving:
            path.discard(id(n))
            continue
        count += 1
        if count > limit:
            return count
        if isinstance(n, (yaml.SequenceNode, yaml.MappingNode)):
            if id(n) in path:
                return limit + 1
            path.add(id(n))
            stack.append((n, True))
            children = n.value if isinstance(n, yaml.SequenceNode) else [x for kv in n.value for x in kv]
            stack.extend((c, False) for c in reversed(children))
    return count


def read_text(path, what: str = "scenario", limit: int = MAX_SCENARIO_BYTES) -> str:
    """A regular file's text, UTF-8, at most ``limit`` bytes; a one-line ScenarioError otherwise."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ScenarioError(what, "file not found", str(path)) from None
    except OSError as exc:
        raise ScenarioError(what, f"cannot read file ({exc.strerror})", str(path)) from None
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError(what, "is not a regular file", str(path))
    if st.st_size > limit:
        raise ScenarioError(what, f"file of {st.st_size} bytes exceeds the limit of {limit} bytes", str(path))
    try:
        with open(p, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise ScenarioError(what, f"cannot read file ({exc.strerror})", str(path)) from None
    if len(data) > limit:
        raise ScenarioError(what, f"file exceeds the limit of {limit} bytes", str(path))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ScenarioError(what, f"is not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line})",
                            str(path)) from None


def read_yaml(path):
    """The content of a scenario file, parsed; a one-line ScenarioError if it cannot be read.

    Regular files only, of at most :data:`MAX_SCENARIO_BYTES`, in UTF-8; a document that
    expands (through aliases) past :data:`MAX_YAML_NODES` nodes, or refers to itself, is
    refused; so are duplicate keys.
    """
    text = read_text(path)
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            if _expanded_nodes(node, MAX_YAML_NODES) > MAX_YAML_NODES:
                raise ScenarioError("scenario", f"expands to more than {MAX_YAML_NODES} values through aliases "
                                                "(or an alias refers to itself)", str(path))
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "cannot parse"
        raise ScenarioError("scenario", f"invalid YAML{where}: {_short(str(problem), 80)}", str(path)) from None
    except ScenarioError:
        raise
    except (ValueError, RecursionError) as exc:  # not a YAMLError: e.g. an integer over Python's 4,300-digit limit
        raise ScenarioError("scenario", f"invalid YAML: {_short(str(exc), 80)}", str(path)) from None
