"""Where clips come from: this project's dataset folder (``format``, written;
``reading``, read and checked), the public code's
pickles (``public``), highway-env episodes (``simulation``), a user's detections
(``detections``), and DPM's frames drawn or decoded (``frames``)."""
