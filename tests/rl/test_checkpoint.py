"""Checkpoints: round trip, and every kind of bad file refused with one line."""

from __future__ import annotations

import os
import pickle
import zipfile

import numpy as np
import pytest
import torch
from gymnasium import spaces

from spikeprof import checkpoint
from spikeprof.errors import SpikeprofError
from spikeprof.nets import build


def cpu_space() -> spaces.Dict:
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, (1, 64, 64), np.uint8),
            "lidar": spaces.Box(0, 255, (3, 75, 75), np.uint8),
            "bev_stack": spaces.Box(0, 255, (4, 64, 64), np.uint8),
        }
    )


def obs_batch(model) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    space = cpu_space()
    return {
        k: torch.randint(0, 256, (3, *space[k].shape), generator=gen, dtype=torch.uint8)
        for k in model.input_keys
    }


def q_values(model, obs) -> torch.Tensor:
    model.eval()
    if model.num_steps > 1:
        model.encoder.seed(4)
    with torch.no_grad():
        return model(obs)


@pytest.mark.parametrize("variant", ["ann", "ttsa", "dqn-4frame"])
def test_round_trip_gives_identical_q_values_and_provenance(tmp_path, variant):
    torch.manual_seed(0)
    model = build(variant, cpu_space(), **({"num_steps": 3} if variant == "ttsa" else {}))
    # Move BN running statistics off their defaults so the buffers are exercised too.
    model.train()
    model(obs_batch(model))
    path = checkpoint.save(
        tmp_path / "net.pt", model, scenario="highway", preset="cpu", meta={"steps": 42, "seed": 7}
    )
    loaded, info = checkpoint.load(path)
    assert torch.equal(q_values(model, obs_batch(model)), q_values(loaded, obs_batch(loaded)))
    assert info["variant"] == variant and info["config"] == model.config
    assert info["scenario"] == "highway" and info["preset"] == "cpu"
    assert info["meta"]["steps"] == 42 and info["meta"]["seed"] == 7
    assert {"spikeprof_version", "torch_version", "date"} <= set(info["meta"])
    assert not loaded.training
    # The file is readable by a plain weights_only load: nothing but tensors and plain data.
    assert torch.load(path, weights_only=True)["format"] == "spikeprof-checkpoint"
    assert [p.name for p in tmp_path.iterdir()] == ["net.pt"]  # no temp file left behind


class _Payload:
    """Unpickling this would create a marker file (via os.mkdir)."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "payload-ran"
    evil = tmp_path / "evil.pt"
    torch.save({"format": "spikeprof-checkpoint", "format_version": 1, "x": _Payload(str(marker))}, evil)
    # Prove the payload is live: an unsafe load would run it.
    probe = tmp_path / "probe-ran"
    torch.save(_Payload(str(probe)), tmp_path / "probe.pt")
    torch.load(tmp_path / "probe.pt", weights_only=False)
    assert probe.exists()
    with pytest.raises(SpikeprofError, match="refusing to load .*could run code.*it was not executed") as err:
        checkpoint.load(evil)
    assert "\n" not in str(err.value)
    assert not marker.exists()


def test_a_raw_pickle_file_is_refused_without_running(tmp_path):
    marker = tmp_path / "payload-ran"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps(_Payload(str(marker)), protocol=2))
    with pytest.raises(SpikeprofError, match="refusing to load"):
        checkpoint.load(evil)
    assert not marker.exists()


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    model = build("ann", cpu_space())
    return checkpoint.save(tmp_path / "good.pt", model, scenario="highway", preset="cpu", meta={"steps": 1})


def test_truncated_file(saved):
    data = saved.read_bytes()
    saved.write_bytes(data[: len(data) // 2])
    with pytest.raises(SpikeprofError, match="not a readable checkpoint") as err:
        checkpoint.load(saved)
    assert "\n" not in str(err.value)


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(SpikeprofError, match="checkpoint not found"):
        checkpoint.load(tmp_path / "nope.pt")
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)  # a torch file, but not ours
    with pytest.raises(SpikeprofError, match="not a spikeprof checkpoint"):
        checkpoint.load(other)


def _random_bytes() -> bytes:
    data = np.random.default_rng(0).bytes(1000)
    assert data[:1] != b"\x80" and data[:2] != b"PK"  # neither a pickle nor a zip by chance
    return data


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"hello, not a checkpoint\n", "is not a torch checkpoint: it is a text file"),
        ("variant: ttsa, caf\u00e9\n".encode(), "is not a torch checkpoint: it is a text file"),
        (_random_bytes(), "is not a torch checkpoint: unrecognised bytes"),
        (b"", "is not a torch checkpoint: the file is empty"),
    ],
    ids=["text", "utf8-text", "random-bytes", "empty"],
)
def test_a_file_that_is_not_a_torch_file_says_so(tmp_path, content, message):
    path = tmp_path / "x.pt"
    path.write_bytes(content)
    with pytest.raises(SpikeprofError) as err:
        checkpoint.load(path)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert "could run code" not in str(err.value)


def test_a_zip_that_torch_did_not_write(tmp_path):
    path = tmp_path / "archive.pt"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("notes.txt", "hello")
    with pytest.raises(SpikeprofError, match="not a torch checkpoint: a zip archive that torch did not"):
        checkpoint.load(path)


def test_a_truncated_legacy_torch_file(tmp_path):
    path = tmp_path / "legacy.pt"
    torch.save({"w": torch.zeros(3)}, path, _use_new_zipfile_serialization=False)
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(SpikeprofError, match="not a readable checkpoint \\(truncated or damaged pickle\\)"):
        checkpoint.load(path)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message of a machine without CUDA")
@pytest.mark.parametrize("location", ["cuda", "cuda:0", torch.device("cuda")])
def test_loading_onto_cuda_without_cuda_is_one_line(saved, location):
    with pytest.raises(SpikeprofError, match="CUDA is not available") as err:
        checkpoint.load(saved, map_location=location)
    assert "\n" not in str(err.value)


def _rewrite(path, edit) -> None:
    payload = torch.load(path, weights_only=True)
    edit(payload)
    torch.save(payload, path)


def test_newer_format_version(saved):
    _rewrite(saved, lambda p: p.update(format_version=checkpoint.FORMAT_VERSION + 1))
    with pytest.raises(SpikeprofError, match="format 2, newer than this spikeprof reads"):
        checkpoint.load(saved)


def test_shape_mismatch_names_the_tensor(saved):
    def widen(payload):
        sd = payload["state_dict"]
        sd["head.fc1.weight"] = torch.zeros(7, sd["head.fc1.weight"].shape[1])

    _rewrite(saved, widen)
    with pytest.raises(
        SpikeprofError, match=r"head\.fc1\.weight has shape \(7, 800\) in the file, \(512, 800\)"
    ):
        checkpoint.load(saved)


def test_config_that_does_not_match_the_variant(saved):
    _rewrite(saved, lambda p: p["config"].pop("d_model"))
    with pytest.raises(SpikeprofError, match="missing \\['d_model'\\]"):
        checkpoint.load(saved)
    _rewrite(saved, lambda p: p.update(variant="transformer"))
    with pytest.raises(SpikeprofError, match="unknown variant 'transformer'"):
        checkpoint.load(saved)


def test_save_refuses_non_plain_metadata_and_missing_folder(tmp_path):
    model = build("dqn-1frame", cpu_space())
    with pytest.raises(SpikeprofError, match="meta\\['rng'\\] is a ndarray"):
        checkpoint.save(tmp_path / "x.pt", model, scenario="highway", preset="cpu", meta={"rng": np.zeros(2)})
    with pytest.raises(SpikeprofError, match="does not exist"):
        checkpoint.save(tmp_path / "missing" / "x.pt", model, scenario="highway", preset="cpu", meta={})
    assert list(tmp_path.iterdir()) == []


def test_file_is_a_zip_of_tensors_only(saved):
    # Sanity: torch's zip container, so truncation is detected by the zip reader.
    assert zipfile.is_zipfile(saved)


def test_a_torch_zip_with_a_damaged_record(saved):
    # Flip bytes inside the stored pickle: still a whole zip, in torch's layout, but unreadable.
    with zipfile.ZipFile(saved) as archive:
        records = {name: archive.read(name) for name in archive.namelist()}
    pkl = next(name for name in records if name.endswith("/data.pkl"))
    records[pkl] = b"\x80\x02" + bytes(range(200, 256)) * 4
    with zipfile.ZipFile(saved, "w") as archive:
        for name, data in records.items():
            archive.writestr(name, data)
    with pytest.raises(SpikeprofError, match=r"not a readable checkpoint \(truncated or damaged torch"):
        checkpoint.load(saved)


def test_a_folder_given_as_a_checkpoint_is_a_one_line_error(tmp_path):
    with pytest.raises(SpikeprofError, match="is a folder, not a checkpoint file"):
        checkpoint.load(tmp_path)
