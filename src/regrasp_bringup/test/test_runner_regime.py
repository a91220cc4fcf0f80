"""The study's regime: refused when unknown (nothing written), stored in meta.json, checked on --resume."""

from __future__ import annotations

from pathlib import Path

import pytest

from regrasp_bringup.core.trials import DEFAULT_REGIME
from regrasp_bringup.experiment.records import TrialStore
from regrasp_bringup.runner import LEGACY_REGIME, StudyMismatch, _check_resume, run_experiment, study_meta


def _meta(regime: str) -> dict:
    return study_meta(trials=2, strategies=["single"], seed=1, max_iterations=1, params_file=None,
                      command=["regrasp"], regime=regime)


def test_an_unknown_regime_is_one_error_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "study"
    assert run_experiment(trials=1, strategies=["single"], seed=0, out=out, regime="foggy", progress=False) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown trial regime 'foggy'" in err[0]
    assert not out.exists()


def test_resume_checks_the_regime(tmp_path: Path) -> None:
    store = TrialStore(tmp_path)
    store.write_meta(_meta(DEFAULT_REGIME))
    assert store.read_meta()["regime"] == DEFAULT_REGIME  # type: ignore[index]
    _check_resume(store, _meta(DEFAULT_REGIME), resume=True)
    with pytest.raises(StudyMismatch, match="regime"):
        _check_resume(store, _meta("ambiguous"), resume=True)
    legacy = _meta(LEGACY_REGIME)
    del legacy["regime"]
    store.write_meta(legacy)  # a study from before regimes ran the miscalibration regime
    _check_resume(store, _meta(LEGACY_REGIME), resume=True)
