"""Too little to measure is said by name (exit 2), never an internal error: a dynamic session whose frames are all
lost, and a rig file whose distortion no lens can have."""

import shutil

import numpy as np
import pandas as pd
import pytest
import yaml

from rigval.cli import main


@pytest.fixture(scope="module")
def dynamic_folder(tmp_path_factory):
    from rigval.io.session import write_session
    from rigval.protocols import load_spec
    from rigval.protocols.dynamic import synthetic_session
    from rigval.protocols.spec import derive_spec
    folder = tmp_path_factory.mktemp("dyn") / "s"
    write_session(folder, synthetic_session(derive_spec(load_spec("dynamic"), parameters={"duration_s": 3.0})))
    return folder


@pytest.mark.slow
def test_a_dynamic_session_whose_every_frame_is_lost_is_refused_with_the_count(dynamic_folder, tmp_path, capsys):
    folder = tmp_path / "lost"
    shutil.copytree(dynamic_folder, folder)
    det = pd.read_csv(folder / "detections.csv", dtype={"led_id": str})
    det = det.groupby("frame").head(3).reset_index(drop=True)      # three spots a frame: too few for a pose
    rng = np.random.default_rng(3)
    det["u_px"] = rng.uniform(0, 2447, len(det))             # where no LED is: nothing can be tracked
    det["v_px"] = rng.uniform(0, 2047, len(det))
    det["led_id"] = np.nan
    det.to_csv(folder / "detections.csv", index=False)
    assert main(["run", "dynamic", "--session", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "frames were tracked" in err and "Traceback" not in err and "expanded uncertainty" not in err


@pytest.mark.parametrize("coefficient, factor", [(0, 100.0), (1, -100.0)])
def test_a_distortion_no_lens_can_have_is_refused_at_the_door(tmp_path, capsys, coefficient, factor):
    from rigval.resources import sample_session_dir
    folder = tmp_path / "s"
    shutil.copytree(sample_session_dir(), folder)
    rig = yaml.safe_load((folder / "rig.yaml").read_text())
    rig["cameras"][1]["distortion"][coefficient] *= factor
    (folder / "rig.yaml").write_text(yaml.safe_dump(rig))
    assert main(["resect", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "cameras[1].distortion" in err and "folds the image" in err and "Traceback" not in err
