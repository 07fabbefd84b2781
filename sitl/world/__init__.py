"""The world around the vehicle: the landing pad and its motion (``pad``), sensor models
(``sensors``) and the seeded start poses (``starts``)."""
