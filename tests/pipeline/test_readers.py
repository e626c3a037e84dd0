"""Reading clouds back by id: many at once, one file pass, against the stored rows."""

from __future__ import annotations

import numpy as np
import pytest

import schemas
from pipeline.dataset.readers import find_cloud, find_clouds
from pipeline.run.errors import UserError
from pipeline.run.layout import POINTCLOUDS_DIR, cloud_files


def test_find_clouds_gives_each_id_its_stored_points_and_normals(built):
    rows = {}
    for path in cloud_files(built / POINTCLOUDS_DIR):
        for r in schemas.read_table(path, schemas.POINTCLOUD_SCHEMA).to_pylist():
            rows[r["hairstyle_id"]] = r
    ids = sorted(rows)[::2]
    got = find_clouds(built / POINTCLOUDS_DIR, [*ids, ids[0]])  # a repeat is one entry
    assert sorted(got) == ids
    for hid in ids:
        want = np.concatenate(
            [np.reshape(rows[hid]["points"], (-1, 3)), np.reshape(rows[hid]["normals"], (-1, 3))],
            axis=1,
        )
        np.testing.assert_array_equal(got[hid], want)
        np.testing.assert_array_equal(find_cloud(built / POINTCLOUDS_DIR, hid), want)
    with pytest.raises(UserError, match=r"no point cloud for \['nope'\]"):
        find_clouds(built / POINTCLOUDS_DIR, [ids[0], "nope"])
