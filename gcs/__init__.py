"""The ground station: the live mission (``gcs serve``), the offline simulator and its experiments
(``gcs simulate``, ``gcs experiments``), the planners and tracker of the paper, the safety layer and the
operators' bridges.  It imports ``vehicles`` (the link layer and the shared core), never ``sim_vehicles``."""
