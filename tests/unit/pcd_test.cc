// Tests for pcd (being written).
