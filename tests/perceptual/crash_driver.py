"""Child process of the crash test: answers trials of a stored session until it is killed.

Usage: python crash_driver.py STORE PARTICIPANT SEED. After each response returns from
:meth:`Session.record` (that is, once it is committed), the child prints "INDEX LABEL". It
waits 4 ms between trials, a (very fast) participant's pace.
"""

from __future__ import annotations

import sys
import time

from perceptual.observer import LabelSpace, make_panel
from perceptual.session import resume_session
from perceptual.store import ResponseStore


def main() -> None:
    store_path, participant, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
    store = ResponseStore(store_path, create=False)
    session = resume_session(store, participant)
    (observer,) = make_panel(1, seed=seed)
    space = LabelSpace(session.response_labels)
    print(f"START {session.current.index}", flush=True)
    while session.current is not None:
        trial = session.current
        label, rt = observer.respond(trial, space)
        time.sleep(0.004)
        session.record(label, rt_ms=rt, input="simulated")
        print(f"{trial.index} {label}", flush=True)
    print("DONE", flush=True)
    store.close()


if __name__ == "__main__":
    main()
