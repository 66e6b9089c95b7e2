"""Support for tests and benches (synthetic flights, the process harness): never imported by the product."""
