"""Errors raised by prpr_nlp. They subclass built-ins, so callers can catch either
``PrprError`` or the built-in (``ValueError``) they would expect."""

#: Longest quoted value in a message: a message stays one short line whatever the input.
MAX_QUOTED = 80


def _quote(value) -> str:
    text = repr(value)
    return text if len(text) <= MAX_QUOTED else text[: MAX_QUOTED - 4] + " ..."


class PrprError(Exception):
    """Base of every error prpr_nlp raises on purpose."""


class ScenarioError(PrprError, ValueError):
    """A scenario file, a value or a command-line option is invalid. The message is one
    line that names the dotted path of the offending key and the bad value (cut short)."""

    def __init__(self, path: str, problem: str, value=None, *, show_value: bool = True):
        path = str(path)  # a YAML key may be a number, a boolean or null (``1: foo``)
        self.path, self.problem, self.value = path, problem, value
        text = f"{path}: {problem}"
        if show_value:
            text += f", got {_quote(value)}"
        super().__init__(" ".join(text.split()))


class ResultsError(ScenarioError):
    """A results folder that cannot be read, plotted or resumed; one line, like a scenario error."""
