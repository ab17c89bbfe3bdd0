"""The REST API by resource: one class per group of endpoints, each over the same
:class:`~piezolab._http.Transport`."""
