"""The unit suite (a package, so its helpers import as ``tests.<module>``)."""
