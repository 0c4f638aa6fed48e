"""Images: refused at ingest when larger than the dataset says, served with bounded memory."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from app.main import create_app
from app.models import Pose
from app.services.images import ImageTooLargeError, display_png
from kvres_core.io.dataset import write_image
from tests.api.conftest import make_settings
from tests.conftest import require_reference
from tests.factories import ingest, login, make_user, sessions, write_v1_dataset


def _decode(content: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None
    return np.asarray(image)


def _admin_dataset(client: TestClient, folder: Path) -> list[dict[str, object]]:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, folder)
    return list(client.get(f"/api/v1/datasets/{job['result']['dataset_id']}/poses").json())


def _point_left_image_at(client: TestClient, pose_id: object, path: Path) -> None:
    with sessions(client)() as session:
        session.execute(update(Pose).where(Pose.id == pose_id).values(left_image=str(path)))
        session.commit()


def test_an_image_larger_than_image_size_is_refused_at_ingest(
    client: TestClient, tmp_path: Path
) -> None:
    folder = write_v1_dataset(tmp_path / "ds", poses=3)
    big = sorted((folder / "images").glob("*.png"))[0]
    write_image(big, np.zeros((1030, 16), np.uint8))
    poses = _admin_dataset(client, folder)
    assert len(poses) == 2
    jobs = client.get("/api/v1/jobs").json()
    log = [line["message"] for line in client.get(f"/api/v1/jobs/{jobs[0]['id']}/log").json()]
    assert any("is 16 x 1030 pixels, expected at most 1024 x 1024 (full)" in m for m in log), log


def test_an_image_over_the_pixel_limit_is_refused_without_decoding(
    client: TestClient, tmp_path: Path
) -> None:
    poses = _admin_dataset(client, write_v1_dataset(tmp_path / "ds", poses=1))
    forged = write_image(tmp_path / "forged.png", np.zeros((2, 2), np.uint8))
    data = bytearray(forged.read_bytes())
    data[16:24] = (20000).to_bytes(4, "big") * 2  # claims 20000 x 20000 pixels
    forged.write_bytes(bytes(data))
    _point_left_image_at(client, poses[0]["id"], forged)
    response = client.get(f"/api/v1/poses/{poses[0]['id']}/images/left")
    assert response.status_code == 422
    assert response.json()["detail"] == (
        f"the left image of pose {poses[0]['id']} has 400000000 pixels, over the limit of 40000000"
    )


def test_previews_are_cached_and_shrunk_to_display_size(tmp_path: Path) -> None:
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings)) as client:
        poses = _admin_dataset(client, write_v1_dataset(tmp_path / "ds", poses=1))
        wide = write_image(tmp_path / "wide.png", np.tile(np.arange(3000, dtype=np.uint16), (8, 1)))
        _point_left_image_at(client, poses[0]["id"], wide)
        url = f"/api/v1/poses/{poses[0]['id']}/images/left"
        first = client.get(url)
        assert first.status_code == 200
        assert _decode(first.content).shape == (5, 2048)
        cache = settings.data_dir / "previews"
        files = sorted(cache.iterdir())
        assert len(files) == 1
        wide.write_bytes(b"")  # the cached preview is served without reading the image again
        os.utime(wide, ns=(files[0].stat().st_mtime_ns, files[0].stat().st_mtime_ns))
        second = client.get(url)
        assert second.status_code == 422  # a changed file is read again: now unreadable


def test_crop_is_full_resolution_around_the_point(client: TestClient, tmp_path: Path) -> None:
    poses = _admin_dataset(client, write_v1_dataset(tmp_path / "ds", poses=1))
    pose_id = poses[0]["id"]
    image = np.random.default_rng(1).integers(0, 4095, (1024, 1024), dtype=np.uint16)
    _point_left_image_at(client, pose_id, write_image(tmp_path / "full.png", image))
    response = client.get(
        f"/api/v1/poses/{pose_id}/images/left/crop", params={"sample": 500, "line": 400}
    )
    assert response.status_code == 200
    assert _decode(response.content).shape == (129, 129)
    edge = client.get(
        f"/api/v1/poses/{pose_id}/images/left/crop",
        params={"sample": 2, "line": 1020, "half_px": 8},
    )
    assert _decode(edge.content).shape == (1024 - 1012, 2 + 8 + 1)  # lines 1012-1023, samples 0-10


def test_a_pds_product_over_the_pixel_limit_is_refused_from_its_label(tmp_path: Path) -> None:
    product = sorted((require_reference() / "mer_edr").glob("*.IMG"))[0]
    with pytest.raises(ImageTooLargeError, match="1048576 pixels, over the limit of 1000"):
        display_png(product, cache_dir=tmp_path, max_pixels=1000)
    assert _decode(display_png(product, cache_dir=tmp_path, max_pixels=2_000_000)).ndim == 2
