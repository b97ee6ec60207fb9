"""Readers and writers: ASL folders, calibration YAML, the sequence catalog, TUM files.

Entry points: ``catalog.load_sequence(seq, data_root)``, ``asl.read_sequence(path)``,
``groundtruth.read_groundtruth_csv(path)``, ``trajectory.write_tum`` / ``read_tum``.
"""
