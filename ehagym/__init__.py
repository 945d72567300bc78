"""ehagym: Gymnasium environments and a controller-evaluation harness for electrohydraulic actuators."""

__version__ = "0.1.0"
