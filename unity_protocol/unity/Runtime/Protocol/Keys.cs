using System;

namespace Bcssn.Sim.Protocol
{
    /// <summary>
    /// Every Zenoh key expression of the protocol (unity_protocol/keys.py). The "v1" is the protocol major
    /// version, so peers of another major version never see each other's data traffic.
    /// </summary>
    public static class Keys
    {
        /// <summary>"bcssn/v1".</summary>
        public const string Prefix = "bcssn/v1";

        /// <summary>
        /// Queryable on the server. The handshake: query with a WorldHello payload; the reply is a ServerInfo,
        /// or an ErrorMessage (e.g. version_mismatch).
        /// </summary>
        public const string ServerInfo = Prefix + "/server/info";

        /// <summary>
        /// World -> server: the handshake, a query with the WorldHello; the reply is a ServerInfo or an ErrorMessage.
        /// The world's own key, which a Zenoh ACL confines to that world's credentials (a server under an ACL takes
        /// no hello on <see cref="ServerInfo"/>).
        /// </summary>
        public static string Hello(string worldId) { return WorldKey(worldId, "hello"); }

        /// <summary>Liveliness token a world holds while it is connected.</summary>
        public static string Alive(string worldId) { return WorldKey(worldId, "alive"); }

        /// <summary>World -> server, streaming: Observation (put); the server keeps only the latest.</summary>
        public static string Observation(string worldId) { return WorldKey(worldId, "observation"); }

        /// <summary>Server -> world, streaming: ActionMessage (put).</summary>
        public static string Action(string worldId) { return WorldKey(worldId, "action"); }

        /// <summary>World -> server: MapMessage as a query, acknowledged with a ServerInfo (a put is accepted too).</summary>
        public static string Map(string worldId) { return WorldKey(worldId, "map"); }

        /// <summary>Queryable on the server, lockstep: query payload Observation, reply ActionMessage or ErrorMessage.</summary>
        public static string Step(string worldId) { return WorldKey(worldId, "step"); }

        /// <summary>World -> server: EpisodeEnd as a query, acknowledged with a ServerInfo.</summary>
        public static string Episode(string worldId) { return WorldKey(worldId, "episode"); }

        /// <summary>Server -> world: ErrorMessage (put) for every refused message.</summary>
        public static string Error(string worldId) { return WorldKey(worldId, "error"); }

        /// <summary>"bcssn/v1/world/{worldId}/{leaf}".</summary>
        /// <exception cref="ArgumentException">The world id is not a valid single key chunk.</exception>
        public static string WorldKey(string worldId, string leaf)
        {
            ValidateWorldId(worldId);
            return Prefix + "/world/" + worldId + "/" + leaf;
        }

        /// <summary>World ids are 1..64 printable characters, none of "/*$?#" and no whitespace.</summary>
        /// <exception cref="ArgumentException">The id breaks that rule.</exception>
        public static void ValidateWorldId(string worldId)
        {
            bool valid = worldId != null && worldId.Length >= 1 && worldId.Length <= 64;
            for (int i = 0; valid && i < worldId.Length; i++)
            {
                char c = worldId[i];
                valid = "/*$?#".IndexOf(c) < 0 && !char.IsWhiteSpace(c) && !char.IsControl(c);
            }
            if (!valid)
                throw new ArgumentException("invalid world id '" + worldId + "': 1-64 printable characters, none of '/*$?#' or spaces", nameof(worldId));
        }
    }
}
