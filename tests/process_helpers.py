"""Shared helper of the tests that run one process's loop body by hand."""

from __future__ import annotations

from vilrt.config import load_runtime
from vilrt.core.runner import ProcessContext
from vilrt.core.stack import runtime_topics


def process_context(ns, tmp_path, name: str, *overrides: str) -> ProcessContext:
    """The context process `name` of the default stack (with `overrides`) gets, every topic
    created in `ns` (None: no topics created), no clock."""
    runtime = load_runtime(overrides=overrides)
    process = next(p for p in runtime.processes if p.name == name)
    topics = runtime_topics(runtime)
    if ns is not None:
        for spec in topics.values():
            ns.create(spec)
    return ProcessContext(runtime, process, ns, None, topics, tmp_path)
