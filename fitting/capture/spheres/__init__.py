"""Light directions from the highlights on reflective spheres in the photos (highlight RTI)."""
