"""The tail every report command of :mod:`evaluation` shares: run, name the missing input, log, write JSON."""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Callable, Optional, Tuple, Type

__all__ = ["write_json", "report_main"]

log = logging.getLogger("evaluation")


def write_json(path: Optional[Path], obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` (parents created) and log it; ``None``: nothing."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2))
    log.info("wrote %s", path)


def report_main(tool: str, compute: Callable[[], Any], describe: Callable[[Any], str], out: Optional[Path],
                errors: Tuple[Type[Exception], ...] = (FileNotFoundError,)) -> int:
    """Exit status of a report command: ``compute()`` the report (one of ``errors``: logged as ``tool: message``,
    status 2), log ``describe(report)``, write it to ``out`` (:func:`write_json`), status 0."""
    try:
        rep = compute()
    except errors as exc:
        log.error("%s: %s", tool, exc)
        return 2
    log.info("%s", describe(rep))
    write_json(out, rep)
    return 0
