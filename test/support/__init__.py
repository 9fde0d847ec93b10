"""What the tests share: paths, message builders, the DDS harness, the mapper process, the
fuzzing strategies and the scan sets the unit tests map (importable as ``support`` through
pytest.ini's ``pythonpath``). No test module imports another test module; they import this."""
