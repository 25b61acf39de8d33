"""Errors raised by prpr_nlp. They subclass built-ins so callers can catch either."""


class ScenarioError(ValueError):
    """A scenario file or value is invalid. The message is one line that names the
    dotted path of the offending key and the bad value."""

    def __init__(self, path: str, problem: str, value=None, *, show_value: bool = True):
        self.path, self.problem, self.value = path, problem, value
        text = f"{path}: {problem}"
        if show_value:
            text += f", got {value!r}"
        super().__init__(text)
