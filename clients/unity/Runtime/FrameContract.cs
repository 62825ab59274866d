// The frame contract (hapticalign docs/conventions.md, frame contract 2) on the Unity side.
// Pure math on UnityEngine.Vector3 / Quaternion only, so it compiles outside Unity too
// (tests/test_unity_client.py builds it with Mono's mcs against stand-ins and checks it against
// clients/fixtures/frames.json).
//
// Unity's OpenXR plugin (and MRTK) read an OpenXR pose as position (x, y, -z) and quaternion
// (-x, -y, z, w): the mirror S = diag(1, 1, -1) on both the world and the body axes. The Touch base
// {D} keeps the OpenHaptics axes (x right, y up, z toward the user, millimetres on the device), so
// under a GameObject at a Unity base_pose a device point (x, y, z) lies at local (x, y, -z) metres.
using UnityEngine;

namespace HapticAlign
{
    public static class FrameContract
    {
        /// <summary>An OpenXR position (m) in Unity's world, and back: (x, y, -z).</summary>
        public static Vector3 MirrorPosition(Vector3 p)
        {
            return new Vector3(p.x, p.y, -p.z);
        }

        /// <summary>An OpenXR orientation in Unity's world, and back: (-x, -y, z, w).</summary>
        public static Quaternion MirrorRotation(Quaternion q)
        {
            return new Quaternion(-q.x, -q.y, q.z, q.w);
        }

        /// <summary>A point given in {D} (OpenHaptics axes, metres) in the local space of a GameObject
        /// placed at a Unity base_pose.</summary>
        public static Vector3 DeviceLocal(Vector3 pDeviceMetres)
        {
            return new Vector3(pDeviceMetres.x, pDeviceMetres.y, -pDeviceMetres.z);
        }

        /// <summary>Where a device point (OpenHaptics, millimetres, as OpenHaptics reports it) lies in
        /// the Unity world, given the Unity base_pose (position m, rotation).</summary>
        public static Vector3 DevicePointInWorld(Vector3 basePosition, Quaternion baseRotation, Vector3 pDeviceMillimetres)
        {
            Vector3 local = DeviceLocal(new Vector3(pDeviceMillimetres.x * 0.001f, pDeviceMillimetres.y * 0.001f,
                                                    pDeviceMillimetres.z * 0.001f));
            return basePosition + baseRotation * local;
        }

        /// <summary>A pose (position, rotation) given in some space, relative to an anchor given in the
        /// same space: the anchor's inverse applied, p' = q_a⁻¹ (p − p_a), q' = q_a⁻¹ q. An app that
        /// sends an anchor's id as world_id publishes its HMD and fingertip this way (docs/clients.md).</summary>
        public static void RelativeTo(Vector3 anchorPosition, Quaternion anchorRotation, Vector3 position, Quaternion rotation,
                                      out Vector3 relPosition, out Quaternion relRotation)
        {
            var inv = new Quaternion(-anchorRotation.x, -anchorRotation.y, -anchorRotation.z, anchorRotation.w);
            relPosition = inv * new Vector3(position.x - anchorPosition.x, position.y - anchorPosition.y, position.z - anchorPosition.z);
            relRotation = inv * rotation;
        }

        /// <summary>The stylus pose in the Unity world from the Unity base_pose and T_D_P (position m
        /// and orientation in {D}'s OpenHaptics axes, as the device reports it).</summary>
        public static void StylusInWorld(Vector3 basePosition, Quaternion baseRotation, Vector3 pStylusDevice,
                                         Quaternion qStylusDevice, out Vector3 position, out Quaternion rotation)
        {
            position = basePosition + baseRotation * DeviceLocal(pStylusDevice);
            rotation = baseRotation * MirrorRotation(qStylusDevice);
        }
    }
}
