// Tests for scan (being written).
