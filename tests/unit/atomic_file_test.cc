// Tests for atomic_file (being written).
