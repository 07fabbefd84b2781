"""Vehicle physics: parameters (``params``), the 6-DOF rigid body (``dynamics``), rotors
(``rotors``), drag and ground effect (``aero``) and wind (``wind``)."""
