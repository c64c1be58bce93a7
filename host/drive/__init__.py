"""The drive API (host/drive/api.py) and `flexjoint drive` (host/drive/cli.py): drives on any
python-can bus, by name, with errors that name the node and the reason."""
from host.drive.api import Batch, Commander, Drive, DriveInfo, DriveNetwork, Sample, JointSetpoint, Stream, error_name
from host.drive.errors import BusOpenError, DriveError, DriveFaulted, DriveRefused, DriveTimeout, NoDrive, ParameterError

__all__ = ["Batch", "Commander", "JointSetpoint", "Drive", "DriveInfo", "DriveNetwork", "Sample", "Stream", "error_name", "BusOpenError",
           "DriveError", "DriveFaulted", "DriveRefused", "DriveTimeout", "NoDrive", "ParameterError"]
