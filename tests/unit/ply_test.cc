// Tests for ply (being written).
