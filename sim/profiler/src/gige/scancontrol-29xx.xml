<?xml version="1.0" encoding="utf-8"?>
<!-- GenICam description of the layerguard emulator of a Micro-Epsilon scanCONTROL 29xx (no
     vendor XML was available: the feature names are those the scanCONTROL Linux SDK uses; the
     raw registers are the interface specification's; the registers at 0x2000xxxx are views
     of the emulator, see sim/profiler/src/gige/registers.rs). -->
<RegisterDescription ModelName="scanCONTROL29xx" VendorName="MICROEPSILON" StandardNameSpace="None"
 ToolTip="layerguard scanCONTROL 29xx emulator"
 SchemaMajorVersion="1" SchemaMinorVersion="1" SchemaSubMinorVersion="0"
 MajorVersion="1" MinorVersion="0" SubMinorVersion="0"
 ProductGuid="6c617965-7267-7561-7264-323958580001" VersionGuid="6c617965-7267-7561-7264-323958580100"
 xmlns="http://www.genicam.org/GenApi/Version_1_1">
 <Category Name="Root"><pFeature>DeviceVendorName</pFeature><pFeature>DeviceModelName</pFeature><pFeature>DeviceVersion</pFeature><pFeature>DeviceManufacturerInfo</pFeature><pFeature>DeviceID</pFeature><pFeature>DeviceSerialNumber</pFeature><pFeature>TransmissionType</pFeature><pFeature>Resolution</pFeature><pFeature>PixelFormat</pFeature><pFeature>Width</pFeature><pFeature>Height</pFeature><pFeature>OffsetX</pFeature><pFeature>OffsetY</pFeature><pFeature>PayloadSize</pFeature><pFeature>MeasuringField</pFeature><pFeature>AcquisitionFrameRateMilliHertz</pFeature><pFeature>AcquisitionMode</pFeature><pFeature>AcquisitionStart</pFeature><pFeature>AcquisitionStop</pFeature></Category>
 <StringReg Name="DeviceVendorName"><ToolTip>Manufacturer</ToolTip><Address>0x48</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <StringReg Name="DeviceModelName"><ToolTip>Model and firmware, as the SDK parses it</ToolTip><Address>0x68</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <StringReg Name="DeviceVersion"><ToolTip>Firmware version</ToolTip><Address>0x88</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <StringReg Name="DeviceManufacturerInfo"><ToolTip>Manufacturer information</ToolTip><Address>0xa8</Address><Length>48</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <StringReg Name="DeviceID"><ToolTip>Serial number</ToolTip><Address>0xd8</Address><Length>16</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <StringReg Name="DeviceSerialNumber"><ToolTip>Serial number</ToolTip><Address>0xd8</Address><Length>16</Length><AccessMode>RO</AccessMode><pPort>Device</pPort></StringReg>
 <Enumeration Name="TransmissionType"><ToolTip>Profile per frame (PROFILE, PARTIAL_PROFILE) or container of profiles</ToolTip><EnumEntry Name="TypeProfile"><Value>1</Value></EnumEntry><EnumEntry Name="TypeContainer"><Value>2</Value></EnumEntry><pValue>TransmissionTypeReg</pValue></Enumeration>
 <IntReg Name="TransmissionTypeReg"><Address>0x20000000</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Enumeration Name="Resolution"><ToolTip>Points per profile: 1280, 640, 320, 160 (transmission modes 2 to 5)</ToolTip><EnumEntry Name="VideoMode10Vita"><Value>2</Value></EnumEntry><EnumEntry Name="VideoMode11Vita"><Value>3</Value></EnumEntry><EnumEntry Name="VideoMode12Vita"><Value>4</Value></EnumEntry><EnumEntry Name="VideoMode13Vita"><Value>5</Value></EnumEntry><pValue>ResolutionReg</pValue></Enumeration>
 <IntReg Name="ResolutionReg"><Address>0x2000001c</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Enumeration Name="PixelFormat"><ToolTip>Mono8 for profiles, Mono16 for containers</ToolTip><EnumEntry Name="Mono8"><Value>17301505</Value></EnumEntry><EnumEntry Name="Mono16"><Value>17825799</Value></EnumEntry><pValue>PixelFormatReg</pValue></Enumeration>
 <IntReg Name="PixelFormatReg"><Address>0x20000004</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Integer Name="Width"><ToolTip>Profiles: bytes per point (64 the full profile); containers: row pixels (read only)</ToolTip><pValue>WidthReg</pValue><Min>4</Min><Max>16384</Max><Inc>4</Inc></Integer>
 <IntReg Name="WidthReg"><Address>0x20000008</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Integer Name="Height"><ToolTip>Profiles: points; containers: profiles per container</ToolTip><pValue>HeightReg</pValue><Min>1</Min><Max>4096</Max><Inc>1</Inc></Integer>
 <IntReg Name="HeightReg"><Address>0x2000000c</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Integer Name="OffsetX"><ToolTip>Profiles: first byte of each point</ToolTip><pValue>OffsetXReg</pValue><Min>0</Min><Max>60</Max><Inc>4</Inc></Integer>
 <IntReg Name="OffsetXReg"><Address>0x20000010</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Integer Name="OffsetY"><ToolTip>Profiles: first point</ToolTip><pValue>OffsetYReg</pValue><Min>0</Min><Max>1276</Max><Inc>4</Inc></Integer>
 <IntReg Name="OffsetYReg"><Address>0x20000014</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <IntReg Name="PayloadSize"><Address>0x20000018</Address><Length>4</Length><AccessMode>RO</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Integer Name="MeasuringField"><ToolTip>Predefined measuring field (0xf0f00880 bits 10-0)</ToolTip><pValue>MeasuringFieldReg</pValue><Min>0</Min><Max>127</Max><Inc>1</Inc></Integer>
 <IntReg Name="MeasuringFieldReg"><Address>0x20000020</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <IntReg Name="AcquisitionFrameRateMilliHertz"><Address>0x20000024</Address><Length>4</Length><AccessMode>RO</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Enumeration Name="AcquisitionMode"><ToolTip>Acquisition mode</ToolTip><EnumEntry Name="Continuous"><Value>0</Value></EnumEntry><pValue>AcquisitionModeReg</pValue></Enumeration>
 <IntReg Name="AcquisitionModeReg"><Address>0x20000028</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Command Name="AcquisitionStart"><pValue>TransmissionEnableReg</pValue><CommandValue>2147483648</CommandValue></Command>
 <IntReg Name="TransmissionEnableReg"><Address>0xf0f00614</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Command Name="AcquisitionStop"><pValue>AcquisitionStopReg</pValue><CommandValue>1</CommandValue></Command>
 <IntReg Name="AcquisitionStopReg"><Address>0x2000002c</Address><Length>4</Length><AccessMode>WO</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg>
 <Port Name="Device"/>
</RegisterDescription>
