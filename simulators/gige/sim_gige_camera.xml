<?xml version="1.0" encoding="utf-8"?>
<!-- The GenICam description `sta sim-gige` serves: SFNC names (GenICam Standard Features
     Naming Convention 2.x) over the register map of Aravis's fake GigE camera (its
     arvfakecamera.h registers, which its GVCP/GVSP code reads). Only what the simulator
     honours is described (no binning, no SingleFrame, no trigger line). Transport-layer
     features (GevSCPSPacketSize, GevHeartbeatTimeout, TLParamsLocked) are Aravis's defaults
     over the GigE Vision bootstrap registers. Chunk data is not offered: Aravis 0.8's fake
     device sends every frame with a plain image leader, so a client would not parse chunks. -->
<RegisterDescription
	ModelName="SimGigE"
	VendorName="STA-EGSE"
	StandardNameSpace="GEV"
	SchemaMajorVersion="1"
	SchemaMinorVersion="1"
	SchemaSubMinorVersion="0"
	MajorVersion="1"
	MinorVersion="0"
	SubMinorVersion="0"
	ToolTip="STA EGSE simulated camera (renders of the simulated world)"
	ProductGuid="5a0f3a52-8f4e-4d0b-9b51-5354412d5347"
	VersionGuid="5a0f3a52-8f4e-4d0b-9b51-000000010000"
	xmlns="http://www.genicam.org/GenApi/Version_1_1"
	xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
	xsi:schemaLocation="http://www.genicam.org/GenApi/Version_1_1 GenApiSchema_Version_1_1.xsd">

	<Category Name="Root" NameSpace="Standard">
		<pFeature>DeviceControl</pFeature>
		<pFeature>ImageFormatControl</pFeature>
		<pFeature>AcquisitionControl</pFeature>
		<pFeature>AnalogControl</pFeature>
		<pFeature>TransportLayerControl</pFeature>
	</Category>

	<!-- Device control: the GigE Vision bootstrap strings -->

	<Category Name="DeviceControl" NameSpace="Standard">
		<pFeature>DeviceVendorName</pFeature>
		<pFeature>DeviceModelName</pFeature>
		<pFeature>DeviceManufacturerInfo</pFeature>
		<pFeature>DeviceVersion</pFeature>
		<pFeature>DeviceSerialNumber</pFeature>
		<pFeature>DeviceUserID</pFeature>
		<pFeature>DeviceScanType</pFeature>
		<pFeature>DeviceSFNCVersionMajor</pFeature>
		<pFeature>DeviceSFNCVersionMinor</pFeature>
		<pFeature>DeviceSFNCVersionSubMinor</pFeature>
	</Category>

	<StringReg Name="DeviceVendorName" NameSpace="Standard">
		<DisplayName>Vendor Name</DisplayName>
		<Address>0x48</Address>
		<Length>32</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<StringReg Name="DeviceModelName" NameSpace="Standard">
		<DisplayName>Model Name</DisplayName>
		<Address>0x68</Address>
		<Length>32</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<StringReg Name="DeviceVersion" NameSpace="Standard">
		<DisplayName>Device Version</DisplayName>
		<Address>0x88</Address>
		<Length>32</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<StringReg Name="DeviceManufacturerInfo" NameSpace="Standard">
		<DisplayName>Manufacturer Info</DisplayName>
		<Address>0xa8</Address>
		<Length>48</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<StringReg Name="DeviceSerialNumber" NameSpace="Standard">
		<DisplayName>Serial Number</DisplayName>
		<Address>0xd8</Address>
		<Length>16</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<StringReg Name="DeviceUserID" NameSpace="Standard">
		<DisplayName>User ID</DisplayName>
		<Address>0xe8</Address>
		<Length>16</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
	</StringReg>

	<Enumeration Name="DeviceScanType" NameSpace="Standard">
		<ImposedAccessMode>RO</ImposedAccessMode>
		<EnumEntry Name="Areascan" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<Value>0</Value>
	</Enumeration>

	<Integer Name="DeviceSFNCVersionMajor" NameSpace="Standard">
		<ImposedAccessMode>RO</ImposedAccessMode>
		<Value>2</Value>
	</Integer>

	<Integer Name="DeviceSFNCVersionMinor" NameSpace="Standard">
		<ImposedAccessMode>RO</ImposedAccessMode>
		<Value>3</Value>
	</Integer>

	<Integer Name="DeviceSFNCVersionSubMinor" NameSpace="Standard">
		<ImposedAccessMode>RO</ImposedAccessMode>
		<Value>0</Value>
	</Integer>

	<!-- Image format control -->

	<Category Name="ImageFormatControl" NameSpace="Standard">
		<pFeature>SensorWidth</pFeature>
		<pFeature>SensorHeight</pFeature>
		<pFeature>WidthMax</pFeature>
		<pFeature>HeightMax</pFeature>
		<pFeature>Width</pFeature>
		<pFeature>Height</pFeature>
		<pFeature>OffsetX</pFeature>
		<pFeature>OffsetY</pFeature>
		<pFeature>PixelFormat</pFeature>
	</Category>

	<Integer Name="SensorWidth" NameSpace="Standard">
		<Description>Width of the sensor, in pixels.</Description>
		<pValue>SensorWidthRegister</pValue>
	</Integer>

	<IntReg Name="SensorWidthRegister" NameSpace="Custom">
		<Address>0x11c</Address>
		<Length>4</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Integer Name="SensorHeight" NameSpace="Standard">
		<Description>Height of the sensor, in pixels.</Description>
		<pValue>SensorHeightRegister</pValue>
	</Integer>

	<IntReg Name="SensorHeightRegister" NameSpace="Custom">
		<Address>0x118</Address>
		<Length>4</Length>
		<AccessMode>RO</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Integer Name="WidthMax" NameSpace="Standard">
		<Description>Largest Width at the current OffsetX.</Description>
		<pValue>WidthMaxValue</pValue>
	</Integer>

	<IntSwissKnife Name="WidthMaxValue" NameSpace="Custom">
		<pVariable Name="W">SensorWidth</pVariable>
		<pVariable Name="X">OffsetXRegister</pVariable>
		<Formula>W - X</Formula>
	</IntSwissKnife>

	<Integer Name="HeightMax" NameSpace="Standard">
		<Description>Largest Height at the current OffsetY.</Description>
		<pValue>HeightMaxValue</pValue>
	</Integer>

	<IntSwissKnife Name="HeightMaxValue" NameSpace="Custom">
		<pVariable Name="H">SensorHeight</pVariable>
		<pVariable Name="Y">OffsetYRegister</pVariable>
		<Formula>H - Y</Formula>
	</IntSwissKnife>

	<Integer Name="Width" NameSpace="Standard">
		<Description>Width of the image, in pixels.</Description>
		<pValue>WidthRegister</pValue>
		<Min>1</Min>
		<pMax>SensorWidth</pMax>
		<Inc>1</Inc>
	</Integer>

	<IntReg Name="WidthRegister" NameSpace="Custom">
		<Address>0x100</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Integer Name="Height" NameSpace="Standard">
		<Description>Height of the image, in pixels.</Description>
		<pValue>HeightRegister</pValue>
		<Min>1</Min>
		<pMax>SensorHeight</pMax>
		<Inc>1</Inc>
	</Integer>

	<IntReg Name="HeightRegister" NameSpace="Custom">
		<Address>0x104</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Integer Name="OffsetX" NameSpace="Standard">
		<Description>Horizontal offset of the image, in pixels.</Description>
		<pValue>OffsetXRegister</pValue>
		<Min>0</Min>
		<pMax>SensorWidth</pMax>
		<Inc>1</Inc>
	</Integer>

	<IntReg Name="OffsetXRegister" NameSpace="Custom">
		<Address>0x130</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Integer Name="OffsetY" NameSpace="Standard">
		<Description>Vertical offset of the image, in pixels.</Description>
		<pValue>OffsetYRegister</pValue>
		<Min>0</Min>
		<pMax>SensorHeight</pMax>
		<Inc>1</Inc>
	</Integer>

	<IntReg Name="OffsetYRegister" NameSpace="Custom">
		<Address>0x134</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<!-- PFNC / GigE Vision pixel format codes. The sensor is 12-bit: Mono8 is DN >> 4,
	     Mono12 and Mono16 carry the DN in 16 bits, Mono12Packed packs two pixels in 3 bytes. -->
	<Enumeration Name="PixelFormat" NameSpace="Standard">
		<DisplayName>Pixel Format</DisplayName>
		<EnumEntry Name="Mono8" NameSpace="Standard">
			<Value>0x01080001</Value>
		</EnumEntry>
		<EnumEntry Name="Mono12" NameSpace="Standard">
			<Value>0x01100005</Value>
		</EnumEntry>
		<EnumEntry Name="Mono12Packed" NameSpace="Standard">
			<Value>0x010C0006</Value>
		</EnumEntry>
		<EnumEntry Name="Mono16" NameSpace="Standard">
			<Value>0x01100007</Value>
		</EnumEntry>
		<pValue>PixelFormatRegister</pValue>
	</Enumeration>

	<IntReg Name="PixelFormatRegister" NameSpace="Custom">
		<Address>0x128</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<!-- Acquisition control -->

	<Category Name="AcquisitionControl" NameSpace="Standard">
		<pFeature>AcquisitionMode</pFeature>
		<pFeature>AcquisitionStart</pFeature>
		<pFeature>AcquisitionStop</pFeature>
		<pFeature>AcquisitionFrameRate</pFeature>
		<pFeature>TriggerSelector</pFeature>
		<pFeature>TriggerMode</pFeature>
		<pFeature>TriggerSource</pFeature>
		<pFeature>TriggerSoftware</pFeature>
		<pFeature>ExposureMode</pFeature>
		<pFeature>ExposureAuto</pFeature>
		<pFeature>ExposureTime</pFeature>
	</Category>

	<!-- The device streams until stopped: Continuous is the one mode it honours. -->
	<Enumeration Name="AcquisitionMode" NameSpace="Standard">
		<EnumEntry Name="Continuous" NameSpace="Standard">
			<Value>1</Value>
		</EnumEntry>
		<pValue>AcquisitionModeRegister</pValue>
	</Enumeration>

	<IntReg Name="AcquisitionModeRegister" NameSpace="Custom">
		<Address>0x12c</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Command Name="AcquisitionStart" NameSpace="Standard">
		<pValue>AcquisitionCommandRegister</pValue>
		<CommandValue>1</CommandValue>
	</Command>

	<Command Name="AcquisitionStop" NameSpace="Standard">
		<pValue>AcquisitionCommandRegister</pValue>
		<CommandValue>0</CommandValue>
	</Command>

	<IntReg Name="AcquisitionCommandRegister" NameSpace="Custom">
		<Address>0x124</Address>
		<Length>4</Length>
		<AccessMode>WO</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<!-- An upper bound: a frame also waits for the render of a new arm pose. -->
	<Float Name="AcquisitionFrameRate" NameSpace="Standard">
		<pValue>AcquisitionFrameRateConverter</pValue>
		<Min>0.1</Min>
		<Max>1000.0</Max>
		<Unit>Hz</Unit>
	</Float>

	<Converter Name="AcquisitionFrameRateConverter" NameSpace="Custom">
		<FormulaTo>1000000 / FROM</FormulaTo>
		<FormulaFrom>1000000 / TO</FormulaFrom>
		<pValue>AcquisitionFramePeriodRegister</pValue>
	</Converter>

	<IntReg Name="AcquisitionFramePeriodRegister" NameSpace="Custom">
		<Address>0x138</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Enumeration Name="TriggerSelector" NameSpace="Standard">
		<EnumEntry Name="FrameStart" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<pValue>TriggerSelectorValue</pValue>
	</Enumeration>

	<Integer Name="TriggerSelectorValue" NameSpace="Custom">
		<Value>0</Value>
	</Integer>

	<Enumeration Name="TriggerMode" NameSpace="Standard">
		<EnumEntry Name="Off" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<EnumEntry Name="On" NameSpace="Standard">
			<Value>1</Value>
		</EnumEntry>
		<pValue>TriggerModeRegister</pValue>
	</Enumeration>

	<IntReg Name="TriggerModeRegister" NameSpace="Custom">
		<Address>0x300</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Enumeration Name="TriggerSource" NameSpace="Standard">
		<EnumEntry Name="Software" NameSpace="Standard">
			<Value>1</Value>
		</EnumEntry>
		<pValue>TriggerSourceRegister</pValue>
	</Enumeration>

	<IntReg Name="TriggerSourceRegister" NameSpace="Custom">
		<Address>0x304</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Command Name="TriggerSoftware" NameSpace="Standard">
		<pValue>TriggerSoftwareRegister</pValue>
		<CommandValue>1</CommandValue>
	</Command>

	<IntReg Name="TriggerSoftwareRegister" NameSpace="Custom">
		<Address>0x30c</Address>
		<Length>4</Length>
		<AccessMode>WO</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Enumeration Name="ExposureMode" NameSpace="Standard">
		<EnumEntry Name="Timed" NameSpace="Standard">
			<Value>1</Value>
		</EnumEntry>
		<Value>1</Value>
	</Enumeration>

	<Enumeration Name="ExposureAuto" NameSpace="Standard">
		<EnumEntry Name="Off" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<Value>0</Value>
	</Enumeration>

	<!-- Microseconds; the device register holds whole microseconds. -->
	<Float Name="ExposureTime" NameSpace="Standard">
		<Description>Exposure time, in microseconds.</Description>
		<pValue>ExposureTimeConverter</pValue>
		<Min>10.0</Min>
		<Max>10000000.0</Max>
		<Unit>us</Unit>
	</Float>

	<Converter Name="ExposureTimeConverter" NameSpace="Custom">
		<FormulaTo>FROM</FormulaTo>
		<FormulaFrom>TO</FormulaFrom>
		<pValue>ExposureTimeRegister</pValue>
	</Converter>

	<IntReg Name="ExposureTimeRegister" NameSpace="Custom">
		<Address>0x120</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<!-- Analog control. Gain is a linear factor (what Camera::set_gain takes); the register
	     holds it in hundredths, read by the simulator's sensor model. -->

	<Category Name="AnalogControl" NameSpace="Standard">
		<pFeature>GainSelector</pFeature>
		<pFeature>Gain</pFeature>
		<pFeature>GainAuto</pFeature>
	</Category>

	<Enumeration Name="GainSelector" NameSpace="Standard">
		<EnumEntry Name="All" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<Value>0</Value>
	</Enumeration>

	<Float Name="Gain" NameSpace="Standard">
		<Description>Analog gain, as a factor (1 = unity).</Description>
		<pValue>GainConverter</pValue>
		<Min>1.0</Min>
		<Max>16.0</Max>
	</Float>

	<Converter Name="GainConverter" NameSpace="Custom">
		<FormulaTo>FROM * 100</FormulaTo>
		<FormulaFrom>TO / 100</FormulaFrom>
		<pValue>GainRegister</pValue>
	</Converter>

	<IntReg Name="GainRegister" NameSpace="Custom">
		<Address>0x110</Address>
		<Length>4</Length>
		<AccessMode>RW</AccessMode>
		<pPort>Device</pPort>
		<Sign>Unsigned</Sign>
		<Endianess>BigEndian</Endianess>
	</IntReg>

	<Enumeration Name="GainAuto" NameSpace="Standard">
		<EnumEntry Name="Off" NameSpace="Standard">
			<Value>0</Value>
		</EnumEntry>
		<Value>0</Value>
	</Enumeration>

	<!-- Transport layer control -->

	<Category Name="TransportLayerControl" NameSpace="Standard">
		<pFeature>PayloadSize</pFeature>
	</Category>

	<IntSwissKnife Name="PayloadSize" NameSpace="Standard">
		<pVariable Name="WIDTH">Width</pVariable>
		<pVariable Name="HEIGHT">Height</pVariable>
		<pVariable Name="PIXELFORMAT">PixelFormat</pVariable>
		<Formula>WIDTH * HEIGHT * ((PIXELFORMAT &gt;&gt; 16) &amp; 0xFF) / 8</Formula>
	</IntSwissKnife>

	<Port Name="Device" NameSpace="Standard">
	</Port>

</RegisterDescription>
