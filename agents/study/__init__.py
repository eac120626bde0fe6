"""The comparison study: every method on every setting, trained and evaluated on held-out seeds.

The study as data and its plan (:mod:`agents.study.config`, whose names are re-exported here), what
one task does and how its results land (:mod:`agents.study.tasks`, through
:mod:`agents.study.adapter`), Ray scheduling (:mod:`agents.study.scheduling`), the driver
(:mod:`agents.study.run`), videos (:mod:`agents.study.videos`), learning curves
(:mod:`agents.study.curves`), the report (:mod:`agents.study.report`) and the ``nav-gym compare``
command (:mod:`agents.study.compare`).
"""

from agents.study.config import (METHODS, Method, StudyConfig, Task, append_event, comparable, is_done, plan, read_json,
                                 write_json_atomic)

__all__ = ["Method", "METHODS", "StudyConfig", "Task", "plan", "comparable", "is_done", "read_json", "write_json_atomic",
           "append_event"]
