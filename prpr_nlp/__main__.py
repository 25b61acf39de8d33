"""``python -m prpr_nlp``: the command line (:mod:`prpr_nlp.cli`).

The signal handlers come first: until the command's own are in place (``cli.main``), a Ctrl-C or SIGTERM while
CasADi and numpy load is exit 130 and one line, as later; nothing is written before then.
"""

import os
import signal
import sys


def _stop_while_starting(signum, frame):
    sys.stderr.write("interrupted\n")
    sys.stderr.flush()
    os._exit(130)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _stop_while_starting)

from .cli import exit_process, main  # noqa: E402

exit_process(main(process=True))
