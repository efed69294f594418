// Tests for json_io (being written).
