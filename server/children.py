"""Child processes that must not outlive the process that started them (a server and worlds under `eval`,
a web viewer under `serve`): Linux's parent-death signal, set through util-linux's ``setpriv
--pdeathsig``, reaches the child when its parent dies however it dies (SIGTERM, SIGKILL, a crash), where
``finally`` blocks and atexit hooks run only on a clean exit. The signal is sent when the *thread* that
started the child ends, so start tied children from a thread that lives as long as they should."""

import shutil
import sys
from typing import Literal

DeathSignal = Literal["INT", "TERM", "KILL"]


def tied(command: list[str], on_parent_death: DeathSignal = "TERM") -> list[str]:
    """``command`` run so that it gets ``on_parent_death`` when this process's starting thread ends;
    unchanged where the kernel or setpriv cannot do that (not Linux, no util-linux)."""
    setpriv = shutil.which("setpriv") if sys.platform.startswith("linux") else None
    return command if setpriv is None else [setpriv, "--pdeathsig", on_parent_death, "--", *command]
