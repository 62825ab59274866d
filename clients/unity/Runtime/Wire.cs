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

        /// <summary>A JSON string literal: quotes, backslashes and control characters escaped.</summary>
        static void Str(StringBuilder sb, string s)
        {
            sb.Append('"');
            foreach (char c in s)
            {
                if (c == '"' || c == '\\') sb.Append('\\').Append(c);
                else if (c < ' ') sb.Append("\\u").Append(((int)c).ToString("x4", CultureInfo.InvariantCulture));
                else sb.Append(c);
            }
            sb.Append('"');
        }

        /// <summary>The hmd.json payload: T_W_H at tNs (the app's own clock, int64 ns).</summary>
        public static string Hmd(long tNs, Vector3 position, Quaternion rotation, long seq)
        {
            return Hmd(tNs, position, rotation, seq, null);
        }

        /// <summary>The hmd.json payload with the app's world: <paramref name="worldId"/> is the
        /// spatial anchor's persistent id when the poses are given relative to that anchor, else this
        /// XR session's id (<see cref="WorldId"/>); null or empty: none sent.</summary>
        public static string Hmd(long tNs, Vector3 position, Quaternion rotation, long seq, string worldId)
        {
            var sb = new StringBuilder(220);
            sb.Append("{\"t_ns\":").Append(tNs.ToString(CultureInfo.InvariantCulture)).Append(',');
            Pose(sb, position, rotation);
            sb.Append(",\"seq\":").Append(seq.ToString(CultureInfo.InvariantCulture));
            if (!string.IsNullOrEmpty(worldId))
            {
                sb.Append(",\"world_id\":");
                Str(sb, worldId);
            }
            sb.Append('}');
            return sb.ToString();
        }

        /// <summary>The world_id an app sends (docs/clients.md, the anchor pattern): the anchor's
        /// persistent id while the anchor is located and the poses are published relative to it,
        /// else the XR session's id (new at every launch, so the daemon marks a stored calibration
        /// from another launch stale instead of using it in a moved origin).</summary>
        public static string WorldId(string anchorId, bool anchorLocated, string sessionId)
        {
            return anchorLocated && !string.IsNullOrEmpty(anchorId) ? anchorId : sessionId;
        }

        /// <summary>A new XR session id: "xr-session-" and a random GUID (32 hex digits).</summary>
        public static string NewSessionId()
        {
            return "xr-session-" + System.Guid.NewGuid().ToString("N");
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
