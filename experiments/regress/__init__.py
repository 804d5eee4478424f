"""The closed-loop regression gate (`optigeo regress`): seeded suites, baselines, JUnit reports."""
