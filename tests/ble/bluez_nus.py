'''python-dbusmock template: BlueZ 5 with one adapter (hci0) and one BLE
robot, `nus-robot-01` at AA:BB:CC:DD:EE:01, offering the Nordic UART Service
with its RX characteristic. Used by tests/ble_link.rs; every WriteValue is
recorded by dbusmock (GetMethodCalls on the characteristic).
'''

import dbus

from dbusmock import mockobject
from dbusmock.templates import bluez5

BUS_NAME = 'org.bluez'
MAIN_OBJ = '/'
SYSTEM_BUS = True
IS_OBJECT_MANAGER = True

DEVICE_IFACE = 'org.bluez.Device1'
SERVICE_IFACE = 'org.bluez.GattService1'
CHAR_IFACE = 'org.bluez.GattCharacteristic1'
NUS_SERVICE = '6e400001-b5a3-f393-e0a9-e50e24dcca9e'
NUS_RX = '6e400002-b5a3-f393-e0a9-e50e24dcca9e'


def set_connected(device, value):
    '''The stock Connect leaves the properties alone; bluez-async waits for
    ServicesResolved, so update both and announce them.'''
    device.connected = value
    changed = {
        'Connected': dbus.Boolean(value, variant_level=1),
        'ServicesResolved': dbus.Boolean(value, variant_level=1),
    }
    device.props[DEVICE_IFACE].update(changed)
    device.EmitSignal(dbus.PROPERTIES_IFACE, 'PropertiesChanged', 'sa{sv}as',
                      [DEVICE_IFACE, changed, []])


def Connect(device):
    set_connected(device, True)


def Disconnect(device):
    set_connected(device, False)


def load(mock, parameters):
    mockobject.objects['/'] = mock
    bluez5.load(mock, parameters)
    bluez5.AddAdapter(mock, 'hci0', 'swarmrig-test')
    path = bluez5.AddDevice(mock, 'hci0', 'AA:BB:CC:DD:EE:01', 'nus-robot-01')
    device = mockobject.objects[path]
    device.AddMethods(DEVICE_IFACE, [
        ('Connect', '', '', Connect),
        ('Disconnect', '', '', Disconnect),
    ])
    service = path + '/service0010'
    # A dummy method: an object with only properties is introspected with its
    # child nodes first, which bluez-async's parser rejects.
    mock.AddObject(service, SERVICE_IFACE, {
        'UUID': dbus.String(NUS_SERVICE, variant_level=1),
        'Primary': dbus.Boolean(True, variant_level=1),
        'Device': dbus.ObjectPath(path, variant_level=1),
    }, [('Dummy', '', '', '')])
    char = service + '/char0011'
    mock.AddObject(char, CHAR_IFACE, {
        'UUID': dbus.String(NUS_RX, variant_level=1),
        'Service': dbus.ObjectPath(service, variant_level=1),
        'Flags': dbus.Array(['write-without-response', 'write'], signature='s', variant_level=1),
        'Value': dbus.Array([], signature='y', variant_level=1),
    }, [
        ('WriteValue', 'aya{sv}', '', ''),
        ('ReadValue', 'a{sv}', 'ay', 'ret = dbus.Array([], signature="y")'),
        ('StartNotify', '', '', ''),
        ('StopNotify', '', '', ''),
    ])
