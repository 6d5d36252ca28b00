"""CAD import: parts, B-rep features, mass properties and suggested relations from STEP files (Open CASCADE via OCP)."""
