"""Measurements of the product itself: the control tick against a naive baseline (`tick`,
`rabbit-cbf bench`), each generated function's call (`functions`, `bench-model`), and the
gait library's off-grid check (`library_check`, `library-check`)."""
