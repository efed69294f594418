// Tests for pcl_boundary (being written).
