// Tests for stage (being written).
