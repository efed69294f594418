// Tests for config (being written).
