"""Marker recordings: C3D (written by ezc3d here), Vicon CSV, TRC; plates; learning."""

import jax
import numpy as np
import pytest

from hrijax import geometry
from hrijax.cli import main, parse_plates
from hrijax.io import Markers, read_markers, write_markers
from hrijax.sim.mocap import PLATE_LAYOUT, MocapNoise, plate_markers
from hrijax.sim.subjects import default_gesture_subjects, perform_gesture
from hrijax.tasks import gestures

pytest.importorskip("ezc3d")

FORMATS = ("c3d", "csv", "trc")
PLATES = {"torso": "T1,T2,T3,T4", "upper": "U1,U2,U3,U4", "lower": "L1,L2,L3,L4"}
LABELS = tuple(f"{p}{k}" for p in "TUL" for k in range(1, 5))
TRUE_ANGLES = [0, 1, 3, 4]  # GestureTrial.angles columns of the thesis' four


def _recording(seed=0, n_steps=60, dropout=0.1):
    """A simulated subject's gesture seen by a marker system: Markers + true angles."""
    subject = jax.tree.map(lambda a: a[0], default_gesture_subjects())
    trial = perform_gesture(jax.random.PRNGKey(seed), subject, "sweep", n_steps)
    noise = MocapNoise(position_std=0.5e-3, dropout_fraction=dropout, dropout_length=4)
    keys = jax.random.split(jax.random.PRNGKey(100 + seed), 3)
    xs = [
        plate_markers(keys[i], trial.rotations[i], trial.positions[i], noise=noise)
        for i in range(3)
    ]
    markers = Markers(np.concatenate([np.asarray(x, np.float64) for x in xs], 1), LABELS, 10.0)
    return markers, np.asarray(trial.angles)[:, TRUE_ANGLES]


@pytest.fixture(scope="module")
def recording():
    return _recording()


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("units", ["mm", "m"])
def test_round_trip_keeps_positions_gaps_labels_and_rate(tmp_path, recording, fmt, units):
    markers, _ = recording
    back = read_markers(write_markers(tmp_path / f"rec.{fmt}", markers, units=units))
    assert back.labels == LABELS and back.rate == 10.0 and back.positions.shape == (60, 12, 3)
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(markers.positions))
    # C3D stores float32: 1e-7 relative (0.1 um at 1 m); the text formats keep repr()
    tol = 2e-7 if fmt == "c3d" else 1e-15
    np.testing.assert_allclose(back.positions, markers.positions, rtol=tol, atol=tol)
    assert np.isnan(markers.positions).any()  # the test covers occlusion


def test_units_are_read_from_the_file_and_never_guessed(tmp_path, recording):
    markers, _ = recording
    path = write_markers(tmp_path / "rec.csv", markers, units="mm")
    text = path.read_text().splitlines()
    assert text[4].split(",")[2] == "mm"  # the units row says mm: values are mm
    text[4] = ",".join(["", ""] + [""] * 36)
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match=r"rec\.csv.*does not state its length unit"):
        read_markers(path)
    assert np.allclose(read_markers(path, units="mm").positions, markers.positions, equal_nan=True)
    mm = write_markers(tmp_path / "mm.trc", markers, units="mm")
    with pytest.raises(ValueError, match=r"mm\.trc.*says units 'mm'"):
        read_markers(mm, units="m")
    with pytest.raises(ValueError, match="unknown units argument"):
        read_markers(mm, units="furlong")


def test_broken_files_raise_errors_naming_the_file(tmp_path, recording):
    markers, _ = recording
    good = write_markers(tmp_path / "good.c3d", markers).read_bytes()
    for n in (0, 100, 600, 1400, len(good) // 2, len(good) - 600):
        bad = tmp_path / f"cut{n}.c3d"
        bad.write_bytes(good[:n])
        with pytest.raises(ValueError, match=f"cut{n}.c3d"):
            read_markers(bad)  # ezc3d alone hangs on some of these, drops frames on others
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"\x02P" + bytes(range(256)) * 8)
    with pytest.raises(ValueError, match="junk.c3d"):
        read_markers(junk)
    unlabeled = markers._replace(labels=tuple(f"*{i}" for i in range(12)))
    with pytest.raises(ValueError, match="unl.c3d: unlabeled"):
        read_markers(write_markers(tmp_path / "unl.c3d", unlabeled))
    trc = write_markers(tmp_path / "cut.trc", markers)
    trc.write_text("\n".join(trc.read_text().splitlines()[:30]) + "\n")
    with pytest.raises(ValueError, match=r"cut\.trc: truncated TRC file \(24 of 60"):
        read_markers(trc)
    csv = write_markers(tmp_path / "bad.csv", markers)
    lines = csv.read_text().splitlines()
    lines[7] = lines[7].replace(",", ",x", 3)
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"bad\.csv, line 8: expected a number"):
        read_markers(csv)
    (tmp_path / "plain.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="plain.csv: no 'Trajectories' section"):
        read_markers(tmp_path / "plain.csv")
    with pytest.raises(ValueError, match="missing.trc: no such file"):
        read_markers(tmp_path / "missing.trc")
    with pytest.raises(ValueError, match="unknown marker file type"):
        read_markers(tmp_path / "rec.bvh")


def test_vicon_csv_with_a_devices_section_and_subject_prefixes(tmp_path):
    text = (
        "Devices\n100\n,,Force\nFrame,Sub Frame,Fx\n,,N\n1,0,0.5\n\n"
        "Trajectories\n100\n,,Arm:A,,,Arm:B,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm\n"
        "1,0,1,2,3,4,5,6\n2,0,,,,7,8,9\n"
    )
    (tmp_path / "nexus.csv").write_text(text)
    m = read_markers(tmp_path / "nexus.csv")
    assert m.labels == ("Arm:A", "Arm:B") and m.rate == 100.0
    np.testing.assert_allclose(m.select("B"), [[[0.004, 0.005, 0.006]], [[0.007, 0.008, 0.009]]])
    assert np.isnan(m.select(["A"])[1]).all()
    with pytest.raises(ValueError, match="no marker 'C'"):
        m.select("C")


def test_plate_convention_recovers_the_layout_and_rotation():
    R = np.asarray(geometry.rotation_from_fixed_xyz(np.array([[0.3, -0.2, 1.1]])))
    x = np.einsum("tij,kj->tki", R, PLATE_LAYOUT) + np.array([0.1, 0.2, 1.0])
    R0, origin = (np.asarray(v) for v in geometry.plate_frame(x))
    np.testing.assert_allclose(R0, R, atol=1e-6)
    np.testing.assert_allclose(origin, [[0.1, 0.2, 1.0]], atol=1e-7)
    np.testing.assert_allclose(geometry.plate_layout(x), PLATE_LAYOUT, atol=1e-6)
    np.testing.assert_allclose(geometry.plate_rotation(x, PLATE_LAYOUT).R, R, atol=1e-5)
    with pytest.raises(ValueError, match="no frame sees every marker"):
        geometry.plate_layout(np.full((3, 4, 3), np.nan))


def test_simulated_mocap_to_c3d_to_angles_equals_the_in_memory_path(tmp_path, recording):
    markers, truth = recording
    in_memory = gestures.recorded_angles(markers, PLATES)
    from_file = gestures.recorded_angles(
        read_markers(write_markers(tmp_path / "r.c3d", markers)), PLATES
    )
    np.testing.assert_array_equal(np.isnan(from_file), np.isnan(in_memory))
    np.testing.assert_allclose(from_file, in_memory, atol=2e-5)  # float32 C3D, float32 SVD
    seen = ~np.isnan(in_memory).any(axis=1)
    assert 0.5 < seen.mean() < 1.0
    rms = np.sqrt(np.mean((in_memory[seen] - truth[seen]) ** 2, axis=0))
    assert (rms < 0.02).all(), rms  # 0.5 mm marker noise on 8 x 5 cm plates


def test_learn_from_recordings_with_gaps_and_unequal_lengths(recording):
    markers, truth = recording
    other, truth2 = _recording(seed=1, n_steps=75, dropout=0.0)
    angles = [gestures.recorded_angles(m, PLATES) for m in (markers, other)]
    result = gestures.learn(angles, gestures.Config(n_steps=50))
    assert result.trajectory.shape == (50, 4) and np.isfinite(result.trajectory).all()
    complete = gestures.learn([truth, truth2], gestures.Config(n_steps=50))
    assert np.sqrt(np.mean((result.trajectory - complete.trajectory) ** 2)) < 0.05
    with pytest.raises(ValueError, match=">= 2 recordings"):
        gestures.learn(angles[:1])
    with pytest.raises(ValueError, match="recording 1 must have shape"):
        gestures.learn([angles[0], angles[1][:, :3]])
    with pytest.raises(ValueError, match="plate 'upper' needs >= 3 markers"):
        gestures.recorded_angles(markers, {**PLATES, "upper": "U1,U2"})


def test_parse_plates():
    assert parse_plates(["torso=a,b,c,upper=d,e,f", "lower=g,h,i,j"]) == {
        "torso": ["a", "b", "c"],
        "upper": ["d", "e", "f"],
        "lower": ["g", "h", "i", "j"],
    }
    with pytest.raises(ValueError, match="before any"):
        parse_plates(["a,b"])


def test_learn_gesture_and_replay_commands(tmp_path, recording, capsys):
    markers, _ = recording
    files = [write_markers(tmp_path / "a.c3d", markers)]
    for seed, fmt in ((1, "csv"), (2, "trc")):
        files.append(write_markers(tmp_path / f"r{seed}.{fmt}", _recording(seed)[0]))
    plates = ",".join(f"{k}={v}" for k, v in PLATES.items())
    out = tmp_path / "gesture.npz"
    argv = ["learn-gesture", *map(str, files), "--plates", plates, "--out", str(out)]
    assert main([*argv, "--n-steps", "40"]) == 0
    assert "learned 40 samples x 4 joints" in capsys.readouterr().out
    from hrijax import io

    learned, header = io.load_with_header(out)
    assert learned.trajectory.shape == (40, 4)
    assert header["config"]["plates"]["torso"] == ["T1", "T2", "T3", "T4"]
    assert main(["replay", str(out), "--speed", "1.0"]) == 0
    text = capsys.readouterr().out
    assert "replayed 40 periods" in text and "RShoulderPitch" in text
    assert main(["learn-gesture", str(files[0]), "--plates", "torso=T1", "--out", str(out)]) == 2
    assert "plates must name" in capsys.readouterr().err
    assert main(["replay", str(out), "--robot", "nao.local"]) == 2


def test_learn_reach_from_recordings_of_a_moving_table(tmp_path, capsys):
    """Simulated reaches in the table's frame, exported as markers with the table
    moved per demo: its plate and the hand marker give back the table-frame demos;
    learn-reach fits and saves the GMM."""
    from hrijax import io
    from hrijax.tasks import reaching

    config = reaching.Config(n_steps=40)
    trials = reaching.sample(jax.random.PRNGKey(0), config, 1, 4, subjects="default")
    corners = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.0, 0.4, 0.0], [0.6, 0.4, 0.0]])
    files = []
    for i in range(4):
        local = np.asarray(trials.demos[0, i])  # the hand in the table's frame
        yaw, shift = 0.3 * (i - 1.5), np.array([0.5 + 0.05 * i, -0.1 * i, 0.7])
        R = np.asarray(geometry.rotation_from_fixed_xyz(np.array([0.0, 0.0, yaw])))
        world = local @ R.T + shift  # a different table pose per demo
        table = corners @ R.T + shift  # (4, 3)
        table = np.broadcast_to(table, (40, 4, 3)).copy()
        table[10:14, 0] = np.nan  # one corner occluded for a while
        positions = np.concatenate([table, world[:, None]], axis=1)
        rec = Markers(positions, ("T1", "T2", "T3", "T4", "hand"), 10.0)
        files.append(write_markers(tmp_path / f"reach{i}.{FORMATS[i % 3]}", rec))
        got = reaching.recorded_reach(read_markers(files[-1]), "T1,T2,T3,T4", "hand")
        np.testing.assert_allclose(got, local, atol=1e-4)  # float32 C3D, the SVD
    out = tmp_path / "reach.npz"
    argv = ["learn-reach", *map(str, files), "--table", "T1,T2,T3,T4", "--hand", "hand"]
    assert main([*argv, "--out", str(out), "--components", "3"]) == 0
    assert "3-component GMM" in capsys.readouterr().out
    model = io.load(out, "gmm")
    assert model.means.shape == (3, 4) and np.isfinite(model.covariances).all()
    assert main([*argv[:-1], "nose", "--out", str(out)]) == 2
    assert "no marker 'nose'" in capsys.readouterr().err
