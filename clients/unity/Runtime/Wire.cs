// The zenoh API's payloads (hapticalign docs/zenoh-api.md) and the WebSocket gateway's frames
// (docs/clients.md), written as JSON text. Pure C# (no UnityEngine JSON), so it compiles outside
// Unity; numbers use the invariant culture with round-trip precision.
using System.Globalization;
using System.Text;
using UnityEngine;

namespace HapticAlign
{
    public static class Wire
    {
        static string N(float v)
        {
            return ((double)v).ToString("R", CultureInfo.InvariantCulture);
        }

        static void Pose(StringBuilder sb, Vector3 p, Quaternion q)
        {
            sb.Append("\"position\":[").Append(N(p.x)).Append(',').Append(N(p.y)).Append(',').Append(N(p.z)).Append("],");
            sb.Append("\"orientation\":[").Append(N(q.x)).Append(',').Append(N(q.y)).Append(',').Append(N(q.z)).Append(',')
              .Append(N(q.w)).Append(']');
        }

        /// <summary>The hmd.json payload: T_W_H at tNs (the app's own clock, int64 ns).</summary>
        public static string Hmd(long tNs, Vector3 position, Quaternion rotation, long seq)
        {
            var sb = new StringBuilder(160);
            sb.Append("{\"t_ns\":").Append(tNs.ToString(CultureInfo.InvariantCulture)).Append(',');
            Pose(sb, position, rotation);
            sb.Append(",\"seq\":").Append(seq.ToString(CultureInfo.InvariantCulture)).Append('}');
            return sb.ToString();
        }

        /// <summary>The fingertip.json payload: the index-tip joint, or tracked:false when the hand is lost.</summary>
        public static string Fingertip(long tNs, bool tracked, Vector3 position, Quaternion rotation, long seq)
        {
            var sb = new StringBuilder(180);
            sb.Append("{\"t_ns\":").Append(tNs.ToString(CultureInfo.InvariantCulture)).Append(',');
            if (tracked)
            {
                Pose(sb, position, rotation);
                sb.Append(",\"tracked\":true");
            }
            else
            {
                sb.Append("\"tracked\":false");
            }
            sb.Append(",\"seq\":").Append(seq.ToString(CultureInfo.InvariantCulture)).Append('}');
            return sb.ToString();
        }

        /// <summary>A gateway put frame carrying a payload on a key such as "xr/hmd".</summary>
        public static string Put(string key, string payloadJson)
        {
            return "{\"op\":\"put\",\"key\":\"" + key + "\",\"payload\":" + payloadJson + "}";
        }

        /// <summary>A gateway sub frame for keys such as "base_pose", "status".</summary>
        public static string Sub(params string[] keys)
        {
            return "{\"op\":\"sub\",\"keys\":[\"" + string.Join("\",\"", keys) + "\"]}";
        }

        /// <summary>A gateway get frame: "status", "base_pose" or a command "cmd/start" ...</summary>
        public static string Get(string key, int id)
        {
            return "{\"op\":\"get\",\"key\":\"" + key + "\",\"id\":" + id.ToString(CultureInfo.InvariantCulture) + "}";
        }
    }
}
