"""The test suite, laid out like the package (tests/estimate/ tests gcomreg/estimate/, ...)."""
