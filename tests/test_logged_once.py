"""Errors that are not worth stopping for are still said once: a recording's unreadable embedded
config (the report goes on without it) and a failing systemd notification socket."""

import logging

from vilrt.analysis.report.load import _effective_config
from vilrt.core.systemd import SystemdNotifier


def test_a_bad_embedded_config_is_logged_and_ignored(caplog):
    with caplog.at_level(logging.WARNING, logger="vilrt.analysis.report"):
        config = _effective_config({"config": "not = [valid", "lap_length_m": "long"})
    assert config == {}
    assert [r.getMessage().split(" (")[0] for r in caplog.records] == [
        "the recording's embedded config is not valid TOML", "the recording's experiment or lap length metadata is unreadable"]


def test_a_failing_notify_socket_is_logged_once(monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "no-such-socket"))
    notifier = SystemdNotifier()
    with caplog.at_level(logging.WARNING, logger="vilrt.core.systemd"):
        for _ in range(3):
            notifier.notify("WATCHDOG=1")
    assert len(caplog.records) == 1 and "sd_notify" in caplog.records[0].getMessage()
